"""Service overhead per frame beyond the pipeline, and frames/s over HTTP for 1 and 2 workers.

    .venv/bin/python bench/service.py [--capture worker/data/sample] [--kind full] [--frames 20]

Overhead = client-observed latency of one frame (submit, queue, worker hand-off, result,
long-poll wake-up; sequential, nothing else queued) minus the pipeline's own
``timings_ms.total``.  A ``noop`` run (``worker.pool:noop_job``: no decoding, no numerics)
measures the same path with a pipeline that costs nothing.  Throughput submits ``--frames``
frames at once through the async SDK and times until the last one is done.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.client import AsyncClient, Client, read_capture  # noqa: E402
from service.demo import LocalServer  # noqa: E402


def overhead(url: str, rig: dict, pngs: dict, params: dict, n: int) -> dict:
    lat, pipe = [], []
    with Client(url) as hs:
        hs.wait(hs.submit(rig=rig, silhouettes=pngs, params=params).id, timeout=600)  # warm
        for _ in range(n):
            t0 = time.perf_counter()
            job = hs.submit(rig=rig, silhouettes=pngs, params=params)
            job = hs.wait(job.id, timeout=600)
            lat.append((time.perf_counter() - t0) * 1e3)
            if job.status != "succeeded":
                raise RuntimeError(f"job {job.id} {job.status}: {job.error}")
            pipe.append(float(job.result.timings_ms.get("total", 0.0)))
    over = [a - b for a, b in zip(lat, pipe, strict=True)]
    return {"latency_ms_median": statistics.median(lat),
            "pipeline_ms_median": statistics.median(pipe),
            "overhead_ms_median": statistics.median(over),
            "overhead_ms_p90": sorted(over)[int(0.9 * (len(over) - 1))]}


async def _throughput(url: str, rig: dict, pngs: dict, params: dict, n: int) -> float:
    async with AsyncClient(url, timeout=120) as hs:
        t0 = time.perf_counter()
        jobs = await asyncio.gather(*[hs.submit(rig=rig, silhouettes=pngs, params=params)
                                      for _ in range(n)])
        done = await asyncio.gather(*[hs.wait(j.id, timeout=1200) for j in jobs])
        elapsed = time.perf_counter() - t0
    bad = [j for j in done if j.status != "succeeded"]
    if bad:
        raise RuntimeError(f"{len(bad)} jobs did not succeed: {bad[0].error}")
    return n / elapsed


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--capture", default=str(ROOT / "worker" / "data" / "sample"))
    p.add_argument("--kind", default="full", choices=("full", "carve"))
    p.add_argument("--resolution", type=int, default=None)
    p.add_argument("--frames", type=int, default=20, help="frames per throughput run")
    p.add_argument("--repeats", type=int, default=20, help="frames per overhead run")
    p.add_argument("--workers", default="1,2")
    p.add_argument("--out", default=str(ROOT / "out" / "bench" / "service.json"))
    args = p.parse_args()

    rig, pngs = read_capture(args.capture)
    params = {"kind": args.kind}
    if args.resolution:
        params["resolution"] = args.resolution
    report: dict = {"capture": args.capture, "params": params, "runs": []}
    cases = [("noop", "worker.pool:noop_job", 1)] + [
        ("pipeline", "worker.pipeline:run_job", int(w)) for w in args.workers.split(",")]
    for label, job_fn, workers in cases:
        with tempfile.TemporaryDirectory() as tmp:
            env = {"HULLSKEL_JOB_FN": job_fn, "HULLSKEL_LOG_LEVEL": "warning",
                   "NUMBA_CACHE_DIR": str(ROOT / ".pytest_cache" / "numba")}
            with LocalServer(Path(tmp), workers=workers, env=env) as server:
                row = {"case": label, "workers": workers,
                       **overhead(server.url, rig, pngs, params, args.repeats),
                       "frames_per_s": asyncio.run(_throughput(server.url, rig, pngs, params,
                                                               args.frames))}
        report["runs"].append(row)
        print(f"{label:<9} workers={workers}  latency {row['latency_ms_median']:7.1f} ms  "
              f"pipeline {row['pipeline_ms_median']:7.1f} ms  overhead {row['overhead_ms_median']:5.1f} ms "
              f"(p90 {row['overhead_ms_p90']:5.1f})  {row['frames_per_s']:6.2f} frames/s", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
