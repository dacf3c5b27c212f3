"""Load: N concurrent clients submit frames and poll them against a local hullskel server.

    .venv/bin/python bench/load.py [--clients 8] [--duration 60] [--soak 300]
                                   [--job pipeline|noop] [--workers 2] [--tenants 2]
                                   [--distinct 600] [--capture DIR (one frame, repeated)]

Starts ``hullskel serve`` on 127.0.0.1 (a free port, a temporary data dir; nothing else
is reachable), with one API key per tenant, so the run also exercises auth and tenancy.
Every frame is distinct and sent once (``--distinct`` of them: a DeepMimic walk at 60 fps
on one random subject and then random subjects and poses, ``bench/throughput.py``'s
``frames_on_disk``, rendered once into ``--frames-dir`` before the clock starts). The
clients loop until the deadline or until the frames run out, whichever comes first (the
report says which): take the next frame, submit it (multipart, its own ``rig`` + its PNGs),
poll ``GET /v1/jobs/{id}`` every ``--poll`` s until the job ends.  ``--capture DIR`` is the
older mode: that one capture repeated, its rig registered once per tenant (``rig_id``); it
hits every cache and the report says ``repeated: true``.  A 429 is the queue saying "later": counted apart,
honoured (``Retry-After``, capped at 2 s), not an error.  Everything else that is not a
2xx, a transport error or a job that did not succeed is an error.

Reported: submit and poll latency p50/p95 (ms), frames/s (jobs succeeded per second of the
run), errors, 429s, and the resident memory of the server and its workers sampled every
second: first/last/max and the slope (MiB/min) of a least-squares line over the samples
after the first 10% of the run (warm-up).  ``--soak 300`` is the 5-minute soak.
Bounded: at most 64 clients and 900 s; loopback only.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402
from hullskel.service.client import read_capture  # noqa: E402
from hullskel.service.demo import LocalServer  # noqa: E402

sys.path.insert(0, str(ROOT / "bench"))
from throughput import frames_on_disk  # noqa: E402

JOB_FNS = {
    "pipeline": "hullskel.worker.pipeline:run_job",
    "noop": "hullskel.worker.executors.task:noop_job",
}
MAX_CLIENTS, MAX_SECONDS = 64, 900


# --------------------------------------------------------------------------- memory


def _tree(pid: int) -> list[int]:
    """``pid`` and all its descendants (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def rss_mib(pid: int) -> float:
    total = 0
    for p in _tree(pid):
        try:
            with open(f"/proc/{p}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1])
                        break
        except OSError:
            continue
    return total / 1024


class MemorySampler(threading.Thread):
    def __init__(self, pid: int, every_s: float = 1.0):
        super().__init__(daemon=True)
        self.pid, self.every_s = pid, every_s
        self.samples: list[tuple[float, float]] = []
        self._halt = threading.Event()

    def run(self) -> None:
        t0 = time.monotonic()
        while not self._halt.is_set():
            self.samples.append((time.monotonic() - t0, rss_mib(self.pid)))
            self._halt.wait(self.every_s)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)

    def summary(self, warmup_fraction: float = 0.1) -> dict:
        if not self.samples:
            return {}
        end = self.samples[-1][0]
        steady = [(t, m) for t, m in self.samples if t >= warmup_fraction * end] or self.samples
        slope = 0.0
        if len(steady) >= 3:
            ts, ms = [t for t, _ in steady], [m for _, m in steady]
            tm, mm = statistics.fmean(ts), statistics.fmean(ms)
            var = sum((t - tm) ** 2 for t in ts)
            slope = sum((t - tm) * (m - mm) for t, m in steady) / var * 60 if var else 0.0
        return {
            "rss_mib_first": round(steady[0][1], 1),
            "rss_mib_last": round(steady[-1][1], 1),
            "rss_mib_max": round(max(m for _, m in self.samples), 1),
            "rss_slope_mib_per_min": round(slope, 2),
            "samples": len(self.samples),
        }


# --------------------------------------------------------------------------- clients


class Stats:
    def __init__(self) -> None:
        self.submit_ms: list[float] = []
        self.poll_ms: list[float] = []
        self.succeeded = 0
        self.rejected_429 = 0
        self.errors: dict[str, int] = {}

    def error(self, what: str) -> None:
        self.errors[what] = self.errors.get(what, 0) + 1


class Frames:
    """The frames the clients share: each distinct frame handed out once, or (``repeat``)
    one capture for ever."""

    def __init__(self, frames: list[tuple[dict, dict]], repeat: bool):
        self.frames, self.repeat, self.next = frames, repeat, 0
        self.ran_out_s: float | None = None

    def take(self, t0: float) -> tuple[dict, dict] | None:
        if self.repeat:
            return self.frames[0]
        if self.next >= len(self.frames):
            if self.ran_out_s is None:
                self.ran_out_s = round(time.monotonic() - t0, 1)
            return None
        self.next += 1
        return self.frames[self.next - 1]


async def client_loop(
    url: str,
    key: str,
    rig_id: str | None,
    frames: Frames,
    params: dict,
    t0: float,
    deadline: float,
    poll_s: float,
    stats: Stats,
) -> None:
    headers = {"Authorization": f"Bearer {key}"}
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=60) as http:
        while time.monotonic() < deadline:
            frame = frames.take(t0)
            if frame is None:
                break
            rig, pngs = frame
            files = [("silhouette", (f"{n}.png", b, "image/png")) for n, b in pngs.items()]
            data = {"params": json.dumps(params)}
            data.update({"rig_id": rig_id} if rig_id else {"rig": json.dumps(rig)})
            t1 = time.perf_counter()
            try:
                r = await http.post("/v1/jobs", data=data, files=files)
            except httpx.HTTPError as exc:
                stats.error(f"submit {type(exc).__name__}")
                await asyncio.sleep(0.5)
                continue
            stats.submit_ms.append((time.perf_counter() - t1) * 1e3)
            if r.status_code == 429:
                stats.rejected_429 += 1
                frames.frames.append(frame)  # not processed: it goes back in the pool
                await asyncio.sleep(min(2.0, float(r.headers.get("retry-after", "1"))))
                continue
            if r.status_code != 202:
                stats.error(f"submit {r.status_code} {r.json().get('title', '')}".strip())
                continue
            job_id = r.json()["id"]
            while True:
                await asyncio.sleep(poll_s)
                t1 = time.perf_counter()
                try:
                    p = await http.get(f"/v1/jobs/{job_id}")
                except httpx.HTTPError as exc:
                    stats.error(f"poll {type(exc).__name__}")
                    continue
                stats.poll_ms.append((time.perf_counter() - t1) * 1e3)
                if p.status_code != 200:
                    stats.error(f"poll {p.status_code}")
                    break
                status = p.json()["status"]
                if status == "succeeded":
                    stats.succeeded += 1
                    break
                if status in ("failed", "cancelled"):
                    stats.error(f"job {status}")
                    break
                if time.monotonic() > deadline + 120:
                    stats.error("job not done 120 s after the deadline")
                    break


def pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    return round(s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))], 2)


async def run_load(
    url: str,
    keys: list[str],
    frames: Frames,
    params: dict,
    clients: int,
    seconds: float,
    poll_s: float,
) -> tuple[Stats, float]:
    rig_ids: list[str | None] = [None] * len(keys)
    if frames.repeat:  # the one capture's rig, registered once per tenant
        async with httpx.AsyncClient(base_url=url, timeout=30) as http:
            for i, key in enumerate(keys):
                r = await http.post(
                    "/v1/rigs", json=frames.frames[0][0], headers={"Authorization": f"Bearer {key}"}
                )
                r.raise_for_status()
                rig_ids[i] = r.json()["id"]
    stats = Stats()
    t0 = time.monotonic()
    deadline = t0 + seconds
    await asyncio.gather(
        *[
            client_loop(
                url, keys[i % len(keys)], rig_ids[i % len(keys)], frames, params, t0, deadline,
                poll_s, stats,
            )
            for i in range(clients)
        ]
    )  # fmt: skip
    return stats, time.monotonic() - t0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench/load.py", description=__doc__.splitlines()[0])
    p.add_argument("--clients", type=int, default=8)
    p.add_argument("--duration", type=float, default=60.0, help="seconds of load")
    p.add_argument("--soak", type=float, help="seconds of soak (overrides --duration; 300 = 5 min)")
    p.add_argument("--job", choices=sorted(JOB_FNS), default="pipeline")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--tenants", type=int, default=2, help="API keys (clients are spread over them)")
    p.add_argument("--resolution", type=int, default=64)
    p.add_argument("--poll", type=float, default=0.1, help="seconds between polls")
    p.add_argument("--max-queue", type=int, default=32)
    p.add_argument(
        "--capture", help="one capture folder, repeated (the older, cache-friendly mode)"
    )
    p.add_argument("--distinct", type=int, default=600, help="distinct frames (each sent once)")
    p.add_argument("--frames-dir", type=Path, default=ROOT / "out" / "bench" / "frames")
    p.add_argument("--out", help="also write the figures as JSON here")
    args = p.parse_args(argv)
    seconds = args.soak if args.soak is not None else args.duration
    if not 1 <= args.clients <= MAX_CLIENTS or not 1 <= seconds <= MAX_SECONDS:
        p.error(f"--clients must be 1..{MAX_CLIENTS} and the run 1..{MAX_SECONDS} s")
    if args.capture:
        frames = Frames([read_capture(args.capture)], repeat=True)
    else:
        n_clip = min(args.distinct, 60)
        folders = frames_on_disk(args.frames_dir, "walk", n_clip, args.distinct - n_clip)
        frames = Frames([read_capture(f) for f in folders], repeat=False)
    keys = [f"load-tenant-{i}-{os.urandom(12).hex()}" for i in range(max(1, args.tenants))]
    params = {"resolution": args.resolution}
    with tempfile.TemporaryDirectory(prefix="hullskel-load-") as tmp:
        server = LocalServer(
            Path(tmp),
            workers=args.workers,
            env={
                "HULLSKEL_JOB_FN": JOB_FNS[args.job],
                "HULLSKEL_API_KEYS": ",".join(keys),
                "HULLSKEL_MAX_QUEUE": str(args.max_queue),
                "HULLSKEL_LOG_LEVEL": "warning",
                "HULLSKEL_MIN_FREE_BYTES": "0",
                "NUMBA_CACHE_DIR": os.environ.get(
                    "NUMBA_CACHE_DIR", str(ROOT / ".pytest_cache" / "numba")
                ),
            },
        )
        print(
            f"starting {args.workers} worker(s), job={args.job} on {server.url} ...",
            file=sys.stderr,
        )
        server.start(ready_timeout=600)
        sampler = MemorySampler(server.proc.pid)  # type: ignore[union-attr]
        sampler.start()
        try:
            print(
                f"{args.clients} clients x {len(keys)} tenants for {seconds:.0f} s", file=sys.stderr
            )
            stats, elapsed = asyncio.run(
                run_load(server.url, keys, frames, params, args.clients, seconds, args.poll)
            )
        finally:
            sampler.stop()
            server.stop()
    out = {
        "job": args.job,
        "workers": args.workers,
        "clients": args.clients,
        "tenants": len(keys),
        "seconds": round(elapsed, 1),
        "resolution": args.resolution,
        "repeated": frames.repeat,
        "distinct_frames": None if frames.repeat else len(frames.frames),
        "ran_out_of_frames_at_s": frames.ran_out_s,
        "frames": stats.succeeded,
        "frames_per_s": round(stats.succeeded / elapsed, 2),
        "submit_ms_p50": pct(stats.submit_ms, 0.5),
        "submit_ms_p95": pct(stats.submit_ms, 0.95),
        "poll_ms_p50": pct(stats.poll_ms, 0.5),
        "poll_ms_p95": pct(stats.poll_ms, 0.95),
        "submits": len(stats.submit_ms),
        "polls": len(stats.poll_ms),
        "rejected_429": stats.rejected_429,
        "errors": sum(stats.errors.values()),
        "error_kinds": stats.errors,
        **sampler.summary(),
        "cpu_count": os.cpu_count(),
    }
    print(json.dumps(out, indent=2))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    return 0 if out["errors"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
