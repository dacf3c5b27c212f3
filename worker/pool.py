"""Executors that run pipeline jobs: a spawn-based process pool (default) and in-process threads.

The service talks to an executor through four things: ``start(on_progress)`` (spawn and warm
up every worker, blocking), ``submit(job_id, payload) -> Future[dict]``, ``cancel(job_id)``
(cooperative: the job stops at its next progress report) and ``rebuild()`` after a worker died.
A future's value is a plain *outcome* dict, never an exception object (custom exceptions do
not always survive pickling)::

    {"ok": True, "result": {...}, "worker": "host:pid", "started_at": epoch_s}
    {"ok": False, "error": {"kind": "input"|"pipeline"|"internal"|"cancelled", "step", "detail",
                            "loc"}, "worker": ..., "started_at": ...}

Progress travels back as ``ProgressEvent`` tuples ``(job_id, stage, fraction, worker)``; the
stage ``"started"`` means a worker picked the job up.  A Dask executor (``distributed.Client
.get_executor()``) slots in by wrapping :func:`run_task` the same way and forwarding events.

This module never imports ``service`` and imports nothing heavy at module level, so the
thread caps set before a worker starts take effect before numpy/numba load.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger("hullskel.pool")

THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class ProgressEvent:
    job_id: str
    stage: str
    fraction: float
    worker: str
    at: float


OnProgress = Callable[[ProgressEvent], None]


class JobCancelled(Exception):
    """Raised inside a worker by the progress callback once the job was cancelled."""


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def threads_per_worker(workers: int, cores: int | None = None) -> int:
    cores = cores or os.cpu_count() or 1
    return max(1, cores // max(1, workers))


def resolve(path: str) -> Callable[..., Any]:
    """``"package.module:function"`` -> the function."""
    module, _, name = path.partition(":")
    if not name:
        raise ValueError(f"job function must look like 'module:function', got {path!r}")
    return getattr(importlib.import_module(module), name)


# --------------------------------------------------------------------------- in the worker

_events: Any = None  # multiprocessing queue installed by the pool initializer
_cancel_dir: Path | None = None


def _watch_parent(parent_pid: int) -> None:
    # An orphaned worker (service SIGKILLed) must not keep burning a core.
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(0)


def _init_process(events: Any, cancel_dir: str, job_fn: str, warm: bool, threads: int,
                  barrier: Any, parent_pid: int) -> None:
    global _events, _cancel_dir
    _events = events
    _cancel_dir = Path(cancel_dir)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    try:
        import cv2

        cv2.setNumThreads(threads)
    except Exception:  # noqa: BLE001 - cv2 is optional for fake job functions
        pass
    if warm:
        warm_up(job_fn)
    if barrier is not None:
        try:
            barrier.wait(timeout=600)
        except Exception:  # noqa: BLE001 - a broken barrier only delays readiness
            pass


def warm_up(job_fn: str) -> None:
    """Import the job function and call its module's ``warm_up()`` (Numba compiles) if any."""
    t0 = time.perf_counter()
    try:
        fn = resolve(job_fn)
        hook = getattr(importlib.import_module(fn.__module__), "warm_up", None)
        if hook is not None and hook is not warm_up:  # jobs living here (noop_job) need none
            hook()
    except Exception as exc:  # noqa: BLE001 - a failed warm-up must not kill the worker
        log.warning("warm-up of %s failed: %s: %s", job_fn, type(exc).__name__, exc)
    log.info("worker %s warmed up in %.1f s", worker_name(), time.perf_counter() - t0)


def _ping() -> str:
    return worker_name()


def _emit(job_id: str, stage: str, fraction: float, sink: Any) -> None:
    event = ProgressEvent(job_id, stage, float(fraction), worker_name(), time.time())
    try:
        if callable(sink):
            sink(event)
        elif sink is not None:
            sink.put(event)
    except Exception:  # noqa: BLE001 - progress is best effort, the job is not
        pass


def _cancelled(job_id: str, cancel_dir: Path | None) -> bool:
    return cancel_dir is not None and (cancel_dir / job_id).exists()


def run_task(job_fn: str, job_id: str, payload: dict, sink: Any = None,
             cancel_dir: str | None = None) -> dict:
    """Run one job in this process and return its outcome dict (see module docstring).

    ``sink`` receives progress events (a queue, a callable, or None for the pool's queue).
    """
    sink = sink if sink is not None else _events
    cdir = Path(cancel_dir) if cancel_dir else _cancel_dir
    started = time.time()
    base = {"worker": worker_name(), "started_at": started}
    _emit(job_id, "started", 0.0, sink)

    def progress(stage: str, fraction: float) -> None:
        if _cancelled(job_id, cdir):
            raise JobCancelled(job_id)
        _emit(job_id, stage, fraction, sink)

    try:
        if _cancelled(job_id, cdir):
            raise JobCancelled(job_id)
        result = resolve(job_fn)(payload, progress=progress)
    except JobCancelled:
        return {**base, "ok": False, "error": {"kind": "cancelled", "step": "", "detail": "cancelled"}}
    except Exception as exc:  # noqa: BLE001 - every failure becomes a problem for the user
        if _cancelled(job_id, cdir):
            return {**base, "ok": False,
                    "error": {"kind": "cancelled", "step": "", "detail": "cancelled"}}
        return {**base, "ok": False, "error": describe_error(exc)}
    if _cancelled(job_id, cdir):
        return {**base, "ok": False, "error": {"kind": "cancelled", "step": "", "detail": "cancelled"}}
    return {**base, "ok": True, "result": result}


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def dumps_compact(obj: Any) -> str:
    """Compact JSON of a result (numpy values as lists/scalars); ValueError on NaN or inf."""
    return json.dumps(obj, default=_json_default, allow_nan=False, separators=(",", ":"))


BLOB_KEYS = ("volume_npz", "preview_png")  # bytes a result carries beside its JSON


def run_task_json(job_fn: str, job_id: str, payload: dict) -> dict:
    """:func:`run_task`, with a successful result serialised here, in the worker, once.

    The outcome then has ``result_json`` (compact JSON text, stored and served as is) and
    ``result_blobs`` (the bytes fields) instead of ``result``, so the service neither walks
    nor re-encodes thousands of floats.  A result that cannot be encoded (NaN) stays a dict:
    the service then refuses it exactly as before.
    """
    outcome = run_task(job_fn, job_id, payload)
    result = outcome.get("result")
    if outcome.get("ok") and isinstance(result, dict):
        rest = {k: v for k, v in result.items() if k not in BLOB_KEYS}
        try:
            text = dumps_compact(rest)
        except (TypeError, ValueError):
            return outcome
        del outcome["result"]
        outcome["result_json"] = text
        outcome["result_blobs"] = {k: result[k] for k in BLOB_KEYS if k in result}
    return outcome


def describe_error(exc: BaseException) -> dict:
    """A picklable description of a job's exception (PipelineError/InputError by duck typing)."""
    step = getattr(exc, "step", None)
    detail = getattr(exc, "detail", None)
    if isinstance(step, str) and isinstance(detail, str):
        kind = "input" if any(c.__name__ == "InputError" for c in type(exc).__mro__) else "pipeline"
        loc = getattr(exc, "loc", None) or []
        return {"kind": kind, "step": step, "detail": detail, "loc": list(loc)}
    return {"kind": "internal", "step": "", "detail": f"{type(exc).__name__}: {exc}", "loc": []}


# --------------------------------------------------------------------------- executors


class _CancelFiles:
    """Cooperative cancel on this machine: a marker file per job in ``cancel_dir`` that the
    job's progress callback checks (workers share the data dir)."""

    cancel_dir: Path

    def cancel(self, job_id: str) -> None:
        self.cancel_dir.mkdir(parents=True, exist_ok=True)
        (self.cancel_dir / job_id).touch()

    def forget(self, job_id: str) -> None:
        (self.cancel_dir / job_id).unlink(missing_ok=True)


class ProcessExecutor(_CancelFiles):
    """``workers`` spawn-started processes, each warmed up before :attr:`ready` is true.

    Thread counts (Numba, OpenMP/BLAS, OpenCV) are capped at ``cores // workers`` so the
    workers do not oversubscribe the machine; Numba's cache lives in ``data_dir/numba``.
    """

    kind = "process"

    def __init__(self, workers: int, data_dir: Path, job_fn: str, warm: bool = True):
        self.capacity = max(1, int(workers))
        self.data_dir = Path(data_dir)
        self.job_fn = job_fn
        self.warm = warm
        self.cancel_dir = self.data_dir / "cancel"
        self.ready = False
        self.restarts = 0
        self._pool: ProcessPoolExecutor | None = None
        self._events: Any = None
        self._drain: threading.Thread | None = None
        self._on_progress: OnProgress | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._procs: dict[int, Any] = {}

    # ---- lifecycle
    def _configure_env(self) -> int:
        threads = threads_per_worker(self.capacity)
        for var in THREAD_ENV:
            os.environ[var] = os.environ.get(f"HULLSKEL_{var}", str(threads))
        os.environ.setdefault("NUMBA_CACHE_DIR", str(self.data_dir / "numba"))
        return threads

    def start(self, on_progress: OnProgress) -> None:
        import multiprocessing as mp

        self._on_progress = on_progress
        self.cancel_dir.mkdir(parents=True, exist_ok=True)
        ctx = mp.get_context("spawn")
        # SimpleQueue writes synchronously: a 'started' event is in the pipe before the job
        # runs, so even a worker that crashes at once has said which job it held.
        self._events = ctx.SimpleQueue()
        self._drain = threading.Thread(target=self._drain_events, name="hullskel-progress",
                                       daemon=True)
        self._drain.start()
        self._spawn(ctx)

    def _spawn(self, ctx: Any = None) -> None:
        import multiprocessing as mp

        ctx = ctx or mp.get_context("spawn")
        threads = self._configure_env()
        barrier = ctx.Barrier(self.capacity)
        pool = ProcessPoolExecutor(
            max_workers=self.capacity, mp_context=ctx, initializer=_init_process,
            initargs=(self._events, str(self.cancel_dir), self.job_fn, self.warm, threads,
                      barrier, os.getpid()),
        )
        t0 = time.perf_counter()
        # One ping per worker: the barrier in the initializer makes each land on its own process.
        pings = [pool.submit(_ping) for _ in range(self.capacity)]
        names = [f.result(timeout=900) for f in pings]
        with self._lock:
            self._pool = pool
            # Our own handles: the pool forgets its processes once it breaks.
            self._procs = dict(getattr(pool, "_processes", None) or {})
            self.ready = True
        log.info("process pool ready: %d workers %s in %.1f s", self.capacity, sorted(names),
                 time.perf_counter() - t0)

    def _drain_events(self) -> None:
        while not self._closed:
            try:
                event = self._events.get()
            except (EOFError, OSError, ValueError):
                return
            if event is None:
                return
            if self._on_progress is not None:
                try:
                    self._on_progress(event)
                except Exception:  # noqa: BLE001
                    log.exception("progress handler failed")

    def submit(self, job_id: str, payload: dict) -> Future:
        with self._lock:
            pool = self._pool
        if pool is None:
            raise BrokenProcessPool("the pool is not running")
        return pool.submit(run_task_json, self.job_fn, job_id, payload)

    def is_worker_death(self, exc: BaseException) -> bool:
        return isinstance(exc, BrokenProcessPool)

    def alive(self, worker: str) -> bool:
        """Whether the worker named ``host:pid`` still runs (for blaming a broken pool)."""
        try:
            pid = int(worker.rsplit(":", 1)[1])
        except (ValueError, IndexError):
            return False
        proc = self._procs.get(pid)
        return proc is not None and proc.exitcode is None

    def exit_code(self, worker: str) -> int | None:
        """Exit code of a worker process of the current pool generation, None while alive/unknown."""
        try:
            proc = self._procs.get(int(worker.rsplit(":", 1)[1]))
        except (ValueError, IndexError):
            return None
        return None if proc is None else proc.exitcode

    def rebuild(self) -> None:
        """Replace a broken pool with a fresh, warmed one (blocking)."""
        with self._lock:
            old, self._pool = self._pool, None
            self.ready = False
        if old is not None:
            old.shutdown(wait=False, cancel_futures=True)
        self.restarts += 1
        if not self._closed:
            self._spawn()

    def shutdown(self) -> None:
        self._closed = True
        self.ready = False
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            procs = list(self._procs.values())
            pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:  # running jobs would otherwise finish first
                if p.is_alive():
                    p.terminate()
            for p in procs:
                p.join(timeout=5)
        if self._events is not None:
            try:
                self._events.put(None)  # ends the drain thread
            except Exception:  # noqa: BLE001
                pass


class ThreadExecutor(_CancelFiles):
    """Jobs in threads of this process: for tests and tiny deployments (no isolation)."""

    kind = "thread"

    def __init__(self, workers: int, data_dir: Path, job_fn: str, warm: bool = False):
        self.capacity = max(1, int(workers))
        self.cancel_dir = Path(data_dir) / "cancel"
        self.job_fn = job_fn
        self.warm = warm
        self.ready = False
        self.restarts = 0
        self._pool: ThreadPoolExecutor | None = None
        self._on_progress: OnProgress | None = None

    def start(self, on_progress: OnProgress) -> None:
        self._on_progress = on_progress
        self.cancel_dir.mkdir(parents=True, exist_ok=True)
        if self.warm:
            warm_up(self.job_fn)
        self._pool = ThreadPoolExecutor(self.capacity, thread_name_prefix="hullskel-job")
        self.ready = True

    def submit(self, job_id: str, payload: dict) -> Future:
        assert self._pool is not None, "start() first"
        return self._pool.submit(run_task, self.job_fn, job_id, payload, self._on_progress,
                                 str(self.cancel_dir))

    def is_worker_death(self, exc: BaseException) -> bool:
        return False

    def alive(self, worker: str) -> bool:
        return True

    def rebuild(self) -> None:
        self.restarts += 1

    def shutdown(self) -> None:
        self.ready = False
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)


def make_executor(kind: str, workers: int, data_dir: Path, job_fn: str, warm: bool = True,
                  dask_address: str | None = None):
    if kind == "dask":
        # the same job function on a Dask cluster: a thin adapter, not a second implementation
        from worker.dask_executor import DaskExecutor

        if not dask_address:
            raise ValueError("executor 'dask' needs a scheduler address (--dask-address / HULLSKEL_DASK_ADDRESS)")
        return DaskExecutor(dask_address, data_dir, job_fn, warm)
    if kind == "process":
        return ProcessExecutor(workers, data_dir, job_fn, warm)
    if kind == "thread":
        return ThreadExecutor(workers, data_dir, job_fn, warm)
    raise ValueError(f"unknown executor {kind!r} (process | thread | dask)")


def noop_job(payload: dict, progress: Callable[[str, float], None] | None = None) -> dict:
    """A job that does no numerics: measures the service's own overhead (bench/service.py)."""
    for stage, frac in (("carving", 0.05), ("field", 0.35), ("skeleton", 0.6), ("rigid", 0.85)):
        if progress:
            progress(stage, frac)
    if progress:
        progress("done", 1.0)
    return {"joints": {}, "timings_ms": {"total": 0.0}, "warnings": ["noop job"],
            "silhouettes": sorted(payload.get("silhouettes") or {})}
