"""Frames per second against the number of workers, for the process pool and for Dask.

Both executors run the same job function on a stream of distinct frames, none submitted
twice: a DeepMimic mocap clip at 60 fps (``--clip``, its 30 fps frames and the midpoints
between them) on one random subject, then a mix of random subjects in the parametric
poses (every third with 4 noisy views), 640x480 PNGs as a rig sends them, written once
to ``--frames-dir`` before any timing (:func:`frames_on_disk`, shared with
``bench/service.py``).  Warm-up (Numba, the common FFT shapes' spectra) and a first round
of one frame per worker are left out of the timing.  The default job function,
:func:`run_job_counted`, is the pipeline's ``run_job`` plus the worker's kernel-spectrum
cache counters after the frame (``hullskel.worker.curve.field.spectrum_cache_info``), so
the table gives the hit rate over the timed frames; the median and p90 of each stage come
from the results' ``timings_ms``.  The Dask runs use an in-process ``LocalCluster`` of
worker processes, one thread each, so the numbers include the scheduler and the
serialisation a real cluster adds, but not a network.

    .venv/bin/python bench/throughput.py                       # full jobs, 1 and 2 workers
    .venv/bin/python bench/throughput.py --kind carve          # carving only
    .venv/bin/python bench/throughput.py --job-fn hullskel.worker.executors.task:noop_job   # executor overhead

Prints a table and writes JSON (``--out``).  Scaling efficiency = fps(n) / (n * fps(1)).
On a machine with fewer cores than workers the efficiency says more about the machine.
Per run it also prints (``cpu`` in the JSON) each job's median wall and CPU time inside
its worker (all the worker's threads) and the worker's thread count, the frame rate the
workers' CPU alone allows (``workers * 1000 / cpu_ms``), the parent process's CPU share of
the wall time and the load average: CPU well above wall means a worker runs more threads
than its share of cores, wall well above CPU that the cores were busy with something else
(other processes, or the other worker), and a parent near 100 % that the service side
serialises the jobs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


MIX_POSES = ("walk", "a_pose", "t_pose", "arms_up", "kick", "stoop", "crouch")
JOB_FN = "throughput:run_job_counted"


def frames_on_disk(
    folder: Path, clip: str = "walk", n_clip: int = 40, n_mix: int = 20, seed: int = 0
) -> list[Path]:
    """The distinct frames as capture folders (``rig.json`` + ``<camera>.png``) under
    ``folder``, rendered once: a folder already written is kept.  The clip first, then
    the mix."""
    import cv2
    import numpy as np

    specs: list[tuple[str, dict]] = []
    for i in range(n_clip):
        specs.append((f"clip-{clip}-s{seed}-{i:03d}", {"clip": i}))
    for i in range(n_mix):
        specs.append((f"mix-s{seed}-{i:03d}", {"mix": i}))
    todo = [(name, spec) for name, spec in specs if not (folder / name / "rig.json").exists()]
    if todo:
        from hullskel.worker import synthetic as syn
        from skeleton import clip_60fps

        poses = clip_60fps(clip, n_clip) if n_clip else []
        subject = syn.Subject.random(seed)
        t0 = time.perf_counter()
        for name, spec in todo:
            if "clip" in spec:
                cap = syn.make_capture(poses[spec["clip"]], n_cameras=7, seed=seed, subject=subject)
            else:
                i = spec["mix"]
                noisy = i % 3 == 2
                cap = syn.make_capture(
                    MIX_POSES[i % len(MIX_POSES)],
                    n_cameras=4 if noisy else 7,
                    seed=seed + 100 + i,
                    subject="random",
                    noise={"ragged": 1.5} if noisy else None,
                )
            out = folder / name
            out.mkdir(parents=True, exist_ok=True)
            for cam, mask in cap.silhouettes.items():
                ok, buf = cv2.imencode(".png", np.where(mask, 255, 0).astype(np.uint8))
                assert ok
                (out / f"{cam}.png").write_bytes(buf.tobytes())
            (out / "rig.json").write_text(json.dumps(cap.rig.to_dict()))
        print(f"rendered {len(todo)} frames into {folder} in {time.perf_counter() - t0:.1f} s")
    return [folder / name for name, _ in specs]


def make_frames(folders: list[Path]) -> list[dict[str, Any]]:
    """Job inputs (rig dict + PNG bytes) read from :func:`frames_on_disk`'s folders."""
    from hullskel.service.client import read_capture

    frames = []
    for f in folders:
        rig, pngs = read_capture(f)
        frames.append({"rig": rig, "silhouettes": pngs, "label": f.name})
    return frames


def run_job_counted(payload: dict, progress: Any = None) -> dict:
    """``hullskel.worker.pipeline.run_job`` plus ``spectrum_cache``: the worker's
    kernel-spectrum cache counters after this frame (a bench job, not the service's);
    ``bench_cpu``: the job's wall and CPU milliseconds (all the worker's threads) and the
    worker's thread count, which tell a worker that oversubscribes its cores (CPU above
    wall) from a machine that is simply busy (wall above CPU)."""
    from hullskel.worker.curve.field import spectrum_cache_info
    from hullskel.worker.pipeline import run_job

    wall, cpu = time.perf_counter(), time.process_time()
    result = run_job(payload, progress=progress)
    result["bench_cpu"] = {
        "wall_ms": (time.perf_counter() - wall) * 1e3,
        "cpu_ms": (time.process_time() - cpu) * 1e3,
        "threads": _thread_count(),
    }
    result["spectrum_cache"] = spectrum_cache_info()
    return result


def _fft_backend() -> str:
    """The field's FFT library here (``ducc0`` or ``scipy``, ``field.fft_backend``)."""
    from hullskel.worker.curve.field import fft_backend

    return fft_backend()


def _thread_count() -> int:
    """Threads of this process (Linux; 0 where /proc is not there)."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 0


def warm_up() -> None:
    """The worker's warm-up for :func:`run_job_counted`: the pipeline's."""
    from hullskel.worker.pipeline import warm_up as pipeline_warm_up

    pipeline_warm_up()


def stage_stats(results: list[dict]) -> dict[str, dict[str, float]]:
    """``{stage: {"median", "p90"}}`` over the results' ``timings_ms``."""
    import numpy as np

    stages: dict[str, list[float]] = {}
    for r in results:
        for k, v in (r.get("timings_ms") or {}).items():
            if isinstance(v, int | float):
                stages.setdefault(k, []).append(float(v))
    return {
        k: {
            "median": round(float(np.median(v)), 1),
            "p90": round(float(np.percentile(v, 90)), 1),
        }
        for k, v in stages.items()
    }


def cpu_stats(results: list[dict]) -> dict[str, Any] | None:
    """Medians of the jobs' wall and CPU ms in the worker, the most threads a worker had,
    and the frame rate the workers' CPU alone allows (``workers * 1000 / cpu_ms``, set by
    :func:`measure`): a measured rate well below it means the cores were shared."""
    import numpy as np

    rows = [r["bench_cpu"] for r in results if "bench_cpu" in r]
    if not rows:
        return None
    return {
        "wall_ms": round(float(np.median([r["wall_ms"] for r in rows])), 1),
        "cpu_ms": round(float(np.median([r["cpu_ms"] for r in rows])), 1),
        "max_threads": max(r["threads"] for r in rows),
    }


def cache_rate(results: list[dict], warm_results: list[dict]) -> dict[str, Any] | None:
    """Hits and misses of the kernel-spectrum cache over the timed frames: the counters
    after each worker's last frame minus those after its warm round (per worker)."""
    last: dict[str, dict] = {}
    base: dict[str, dict] = {}
    for r in warm_results:
        if "spectrum_cache" in r:
            base[r["_worker"]] = r["spectrum_cache"]
    for r in results:
        if "spectrum_cache" in r:
            last[r["_worker"]] = r["spectrum_cache"]  # counters only grow: the last is max
    if not last:
        return None
    hits = misses = 0
    for w, c in last.items():
        b = base.get(w, {"hits": 0, "misses": 0})
        hits += max(c["hits"] - b["hits"], 0)
        misses += max(c["misses"] - b["misses"], 0)
    n = hits + misses
    return {"hits": hits, "misses": misses, "hit_rate": round(hits / n, 3) if n else None}


def _payload(frame: dict, params: dict) -> dict:
    return {
        "kind": params.get("kind", "full"),
        "rig": frame["rig"],
        "silhouettes": frame["silhouettes"],
        "params": params,
        "volume": None,
    }


def run_round(executor: Any, frames: list[dict], params: dict, tag: str) -> tuple[float, list]:
    t0 = time.perf_counter()
    futures = [executor.submit(f"{tag}-{i}", _payload(fr, params)) for i, fr in enumerate(frames)]
    outcomes = [f.result(timeout=1800) for f in futures]
    return time.perf_counter() - t0, outcomes


def _result_of(outcome: dict) -> dict:
    """The result dict of a successful outcome: the pool sends it as JSON text (result_json);
    ``_worker`` is the worker that ran it."""
    result = json.loads(outcome["result_json"]) if "result_json" in outcome else outcome["result"]
    return {**result, "_worker": str(outcome.get("worker"))}


def measure(
    kind: str, workers: int, frames: list[dict], params: dict, job_fn: str, cores: int
) -> dict[str, Any]:
    threads = max(1, cores // workers)
    caps = {f"HULLSKEL_{v}": str(threads) for v in THREAD_ENV}
    if os.environ.get("NUMBA_CACHE_DIR"):
        caps["NUMBA_CACHE_DIR"] = os.environ["NUMBA_CACHE_DIR"]
    # the workers (Dask's included) import this module for the default job function
    caps["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(ROOT / "bench"), str(ROOT), os.environ.get("PYTHONPATH", "")) if p
    )
    os.environ.update(caps)
    cluster = client = None
    with tempfile.TemporaryDirectory(prefix="hullskel-bench-") as tmp:
        t0 = time.perf_counter()
        if kind == "process":
            from hullskel.worker.executors.process import ProcessExecutor

            executor: Any = ProcessExecutor(workers, Path(tmp), job_fn, warm=True)
        else:
            from distributed import Client, LocalCluster
            from hullskel.worker.executors.dask import DaskExecutor

            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                env=caps,
            )
            client = Client(cluster, set_as_default=False, direct_to_workers=True)
            executor = DaskExecutor(client=client, data_dir=tmp, job_fn=job_fn, warm=True)
        executor.start(lambda event: None)
        startup = time.perf_counter() - t0
        try:
            _, warm = run_round(executor, frames[:workers], params, "warm")
            # the parent's own CPU over the timed round: submitting, unpickling and
            # waking futures (a serialising parent would show here, near wall)
            parent0, load0 = time.process_time(), os.getloadavg()[0]
            wall, outcomes = run_round(executor, frames[workers:], params, "run")
            parent_cpu = time.process_time() - parent0
            load1 = os.getloadavg()[0]
        finally:
            executor.shutdown()
            if client is not None:
                client.close()
                cluster.close()
    failed = [o for o in outcomes if not o["ok"]]
    results = [_result_of(o) for o in outcomes if o["ok"]]
    warm_results = [_result_of(o) for o in warm if o["ok"]]
    job_ms = [r.get("timings_ms", {}).get("total", 0.0) for r in results]
    return {
        "executor": kind,
        "workers": workers,
        "threads_per_worker": threads,
        "frames": len(outcomes),
        "wall_s": round(wall, 3),
        "fps": round(len(outcomes) / wall, 3),
        "failed": len(failed),
        "first_error": failed[0]["error"] if failed else None,
        "job_ms_mean": round(sum(job_ms) / max(1, len(job_ms)), 1),
        "stages_ms": stage_stats(results),
        "spectrum_cache": cache_rate(results, warm_results),
        "cpu": _cpu_row(cpu_stats(results), workers, parent_cpu, wall, (load0, load1)),
        "startup_s": round(startup, 1),
        "workers_used": sorted({str(o["worker"]) for o in outcomes}),
    }


def _cpu_row(stats: dict | None, workers: int, parent_cpu: float, wall: float, load) -> dict:
    out = dict(stats or {})
    if stats and stats["cpu_ms"] > 0:
        out["cpu_bound_fps"] = round(workers * 1e3 / stats["cpu_ms"], 2)
    out["parent_cpu_share"] = round(parent_cpu / wall, 3) if wall > 0 else None
    out["load_avg"] = [round(v, 2) for v in load]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clip-frames", type=int, default=40, help="frames of the 60 fps clip")
    ap.add_argument("--mix", type=int, default=20, help="frames of the subject/pose mix")
    ap.add_argument("--clip", default="walk", help="DeepMimic clip")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames-dir", type=Path, default=ROOT / "out" / "bench" / "frames")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument(
        "--executors", nargs="+", default=["process", "dask"], choices=["process", "dask"]
    )
    ap.add_argument("--kind", default="full", choices=["full", "carve"])
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--job-fn", default=JOB_FN)
    ap.add_argument("--cores", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    frames = make_frames(frames_on_disk(args.frames_dir, args.clip, args.clip_frames, args.mix))
    png_kb = sum(len(v) for v in frames[0]["silhouettes"].values()) / 1024
    params = {"kind": args.kind, "resolution": args.resolution}
    rows = []
    for kind in args.executors:
        for n in args.workers:
            row = measure(kind, n, frames, params, args.job_fn, args.cores)
            rows.append(row)
            print(json.dumps(row), flush=True)
    for row in rows:
        one = next(
            (r for r in rows if r["executor"] == row["executor"] and r["workers"] == 1), None
        )
        row["efficiency"] = (
            round(row["fps"] / (row["workers"] * one["fps"]), 3) if one and one["fps"] else None
        )

    print(
        f"\n{args.kind} jobs, resolution {args.resolution}, {len(frames)} distinct frames "
        f"({args.clip_frames} {args.clip} 60 fps, {args.mix} mix; {png_kb:.1f} kB of PNG "
        f"the first), each run once, {args.cores} cores, job {args.job_fn}, FFT {_fft_backend()}"
    )
    print(
        f"{'executor':<9} {'workers':>7} {'frames/s':>9} {'efficiency':>10} {'job ms':>8} "
        f"{'failed':>6}"
    )
    for r in rows:
        eff = "" if r["efficiency"] is None else f"{r['efficiency']:.2f}"
        print(
            f"{r['executor']:<9} {r['workers']:>7} {r['fps']:>9.2f} {eff:>10} "
            f"{r['job_ms_mean']:>8.1f} {r['failed']:>6}"
        )
    for r in rows:
        cache = r["spectrum_cache"]
        hit = (
            "not exposed by this job"
            if cache is None
            else (f"{cache['hits']} hits / {cache['misses']} misses (rate {cache['hit_rate']})")
        )
        print(f"\n{r['executor']} x{r['workers']}: median / p90 ms per stage; spectrum cache {hit}")
        print("  " + "  ".join(f"{k} {v['median']}/{v['p90']}" for k, v in r["stages_ms"].items()))
        c = r.get("cpu") or {}
        if "cpu_ms" in c:
            print(
                f"  per job in the worker: wall {c['wall_ms']} ms, CPU {c['cpu_ms']} ms "
                f"(medians), up to {c['max_threads']} threads; the workers' CPU allows "
                f"{c.get('cpu_bound_fps', '-')} frames/s; parent CPU "
                f"{100 * (c['parent_cpu_share'] or 0):.0f}% of the wall; load average "
                f"{c['load_avg'][0]} -> {c['load_avg'][1]}"
            )
    if args.out:
        args.out.write_text(
            json.dumps(
                {
                    "machine": {
                        "cores": args.cores,
                        "cpu": platform.processor() or platform.machine(),
                        "python": platform.python_version(),
                    },
                    # the workers inherit this process's environment (HULLSKEL_FFT)
                    "fft_backend": _fft_backend(),
                    "params": params,
                    "frames": len(frames),
                    "png_kb_per_frame": round(png_kb, 1),
                    "job_fn": args.job_fn,
                    "rows": rows,
                },
                indent=1,
            )
            + "\n"
        )
    return 1 if any(r["failed"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
