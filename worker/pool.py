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

import contextlib
import importlib
import json
import logging
import os
import signal
import socket
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import orjson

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

_events: Any = None  # the progress sink of a pool worker (its pipe to the service)
_cancel_dir: Path | None = None


def _watch_parent(parent_pid: int) -> None:
    # An orphaned worker (service SIGKILLed) must not keep burning a core.
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(0)


class _PipeSink:
    """Progress events into the worker's pipe, ahead of the outcome, in order.

    ``Connection.send`` writes synchronously: a ``started`` event is in the pipe before the
    job runs, so even a worker that crashes at once has said which job it held.
    """

    def __init__(self, conn: Any):
        self.conn = conn
        self.lock = threading.Lock()

    def put(self, event: ProgressEvent) -> None:
        with self.lock:
            self.conn.send(("progress", event))


def _worker_main(conn: Any, cancel_dir: str, job_fn: str, warm: bool, threads: int,
                 parent_pid: int) -> None:
    """A pool worker: warm up, say ready, then run jobs from the pipe one at a time."""
    global _events, _cancel_dir
    # Ctrl-C reaches the whole process group: the service decides, and stops its workers
    # itself; a worker that died of it would look like a crash and set off a rebuild.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sink = _events = _PipeSink(conn)
    _cancel_dir = Path(cancel_dir)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    try:
        import cv2

        cv2.setNumThreads(threads)
    except Exception:  # noqa: BLE001 - cv2 is optional for fake job functions
        pass
    if warm:
        warm_up(job_fn)
    with sink.lock:
        conn.send(("ready", worker_name()))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):  # the service is gone or stopping
            return
        if message is None:
            return
        job_id, payload = message
        outcome = run_task_json(job_fn, job_id, payload)
        with sink.lock:
            try:  # pickled before anything is written: a refusal leaves the pipe clean
                conn.send(("done", job_id, outcome))
            except Exception as exc:  # noqa: BLE001 - a job function returned something odd
                conn.send(("done", job_id, {
                    "ok": False, "worker": outcome.get("worker"),
                    "started_at": outcome.get("started_at"),
                    "error": {"kind": "internal", "step": "", "loc": [],
                              "detail": f"the job's outcome cannot be sent back: "
                                        f"{type(exc).__name__}: {exc}"}}))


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
    """Compact JSON of a result (numpy values as lists/scalars); ValueError on NaN or inf.

    orjson encodes a 34 kB result in about 0.05 ms against about 1 ms for the json module,
    which was a tenth of the service's per-frame overhead.  orjson writes NaN and inf as
    ``null`` instead of refusing them, so any text holding ``null`` is encoded again by the
    json module, which refuses them (results rarely hold a null; views are small).
    """
    try:
        text = orjson.dumps(obj, default=_json_default, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:  # what orjson does not take (ints past 64 bits, odd keys): json decides
        text = b"null"
    if b"null" not in text:
        return text.decode()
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


@dataclass
class _Slot:
    """The service's side of one worker process: its pipe and the job it holds."""

    proc: Any
    conn: Any
    name: str = ""
    job: tuple[str, Future] | None = None


class ProcessExecutor(_CancelFiles):
    """``workers`` spawn-started processes, each warmed up before :attr:`ready` is true.

    Each worker has its own duplex pipe: the dispatching thread writes a job straight into
    an idle worker's pipe, and one reader thread takes progress events and outcomes from all
    of them.  (``ProcessPoolExecutor`` passes every job through a manager thread and a feeder
    thread, and each outcome back through the manager: about 2 ms a job of hand-offs on a
    small machine, a sixth of the service's overhead.)  Semantics follow the standard pool:
    a worker that dies breaks the pool, every job in flight fails with ``BrokenProcessPool``
    and the other workers are stopped with SIGTERM, so the one that died by itself is the one
    blamed (:meth:`exit_code`); :meth:`rebuild` starts a fresh set.

    Thread counts (Numba, OpenMP/BLAS, OpenCV) are capped at ``cores // workers`` so the
    workers do not oversubscribe the machine; Numba's cache lives in ``data_dir/numba``.
    """

    kind = "process"
    START_TIMEOUT_S = 900.0  # a first warm-up compiles every Numba kernel

    def __init__(self, workers: int, data_dir: Path, job_fn: str, warm: bool = True):
        self.capacity = max(1, int(workers))
        self.data_dir = Path(data_dir)
        self.job_fn = job_fn
        self.warm = warm
        self.cancel_dir = self.data_dir / "cancel"
        self.ready = False
        self.restarts = 0
        self._on_progress: OnProgress | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._broken = False
        self._slots: list[_Slot] = []
        self._pending: list[tuple[str, dict, Future]] = []  # beyond capacity (direct users)
        self._reader: threading.Thread | None = None
        self._wake: Any = None
        self._procs: dict[int, Any] = {}

    # ---- lifecycle
    def _configure_env(self) -> int:
        threads = threads_per_worker(self.capacity)
        for var in THREAD_ENV:
            os.environ[var] = os.environ.get(f"HULLSKEL_{var}", str(threads))
        os.environ.setdefault("NUMBA_CACHE_DIR", str(self.data_dir / "numba"))
        return threads

    def start(self, on_progress: OnProgress) -> None:
        self._on_progress = on_progress
        self.cancel_dir.mkdir(parents=True, exist_ok=True)
        self._spawn()

    def _spawn(self) -> None:
        import multiprocessing as mp
        from multiprocessing.connection import wait

        ctx = mp.get_context("spawn")
        threads = self._configure_env()
        t0 = time.perf_counter()
        slots = []
        for _ in range(self.capacity):
            parent, child = ctx.Pipe(duplex=True)
            proc = ctx.Process(target=_worker_main, daemon=True, name="hullskel-worker",
                               args=(child, str(self.cancel_dir), self.job_fn, self.warm,
                                     threads, os.getpid()))
            proc.start()
            child.close()
            slots.append(_Slot(proc, parent))
        waiting = {s.conn: s for s in slots}
        deadline = time.monotonic() + self.START_TIMEOUT_S
        try:
            while waiting:
                if self._closed:
                    raise BrokenProcessPool("the pool was shut down while starting")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"workers not warmed up after {self.START_TIMEOUT_S:.0f} s")
                sentinels = {s.proc.sentinel: s for s in waiting.values()}
                for ready in wait([*waiting, *sentinels], timeout=min(left, 5.0)):
                    slot = waiting.get(ready) or sentinels[ready]
                    if slot.conn not in waiting:  # its pipe and its sentinel both fired
                        continue
                    try:
                        kind, name = slot.conn.recv()
                    except (EOFError, OSError):
                        raise BrokenProcessPool(
                            f"a worker exited with code {slot.proc.exitcode} while warming up"
                        ) from None
                    slot.name = name
                    waiting.pop(slot.conn, None)
        except BaseException:
            self._stop_slots(slots)
            raise
        with self._lock:
            self._slots = slots
            # Our own handles by pid, for blame after the pool broke (exit_code).
            self._procs = {s.proc.pid: s.proc for s in slots}
            self._broken = False
            self.ready = True
        # The reader is stopped (woken through this pipe, then joined) before its connections
        # are closed: a read on a closed one could otherwise land on a reused descriptor.
        wake_r, self._wake = ctx.Pipe(duplex=False)
        self._reader = threading.Thread(target=self._read, args=(slots, wake_r),
                                        name="hullskel-pool-reader", daemon=True)
        self._reader.start()
        log.info("process pool ready: %d workers %s in %.1f s", self.capacity,
                 sorted(s.name for s in slots), time.perf_counter() - t0)

    # ---- the reader thread: progress, outcomes, deaths
    def _read(self, slots: list[_Slot], wake: Any) -> None:
        from multiprocessing.connection import wait

        by_conn = {s.conn: s for s in slots}
        by_sentinel = {s.proc.sentinel: s for s in slots}
        try:
            while not self._closed:
                with self._lock:
                    if self._slots is not slots:
                        return  # this generation was replaced
                ready = wait([*by_conn, *by_sentinel, wake], timeout=1.0)
                if wake in ready:  # shutdown or rebuild: stop before the pipes close
                    return
                if self._handle(ready, by_conn, by_sentinel):
                    return
        finally:
            wake.close()

    def _handle(self, ready: list, by_conn: dict, by_sentinel: dict) -> bool:
        """Take what ``ready`` holds; True once a worker died (the pool is then broken)."""
        dead = None
        for obj in ready:
            slot = by_conn.get(obj)
            if slot is None:  # a sentinel: the process ended
                dead = by_sentinel[obj]
                continue
            if not self._take(slot):
                dead = slot
        if dead is not None:
            self._take_all(dead)  # what it said before it died (its 'started' event)
            self._break(dead)
            return True
        return False

    def _take(self, slot: _Slot) -> bool:
        """Handle one message of ``slot``; False when its pipe is closed (the worker died)."""
        try:
            message = slot.conn.recv()
        except (EOFError, OSError):
            return False
        if message[0] == "progress":
            if self._on_progress is not None:
                try:
                    self._on_progress(message[1])
                except Exception:  # noqa: BLE001
                    log.exception("progress handler failed")
        elif message[0] == "done":
            with self._lock:
                held, slot.job = slot.job, None
                nxt = self._pending.pop(0) if self._pending else None
                if nxt is not None:
                    slot.job = (nxt[0], nxt[2])
            if nxt is not None:
                self._send(slot, nxt[0], nxt[1], nxt[2])
            if held is not None and held[0] == message[1]:
                held[1].set_result(message[2])  # done callbacks run here, as in the stdlib pool
        return True

    def _take_all(self, slot: _Slot) -> None:
        try:
            while slot.conn.poll() and self._take(slot):
                pass
        except (EOFError, OSError):
            pass

    def _break(self, dead: _Slot) -> None:
        """A worker died: stop the others, fail every job in flight (the pool is broken)."""
        with self._lock:
            self._broken = True
            slots = list(self._slots)
            futures = [s.job[1] for s in slots if s.job is not None]
            futures += [f for _, _, f in self._pending]
            for s in slots:
                s.job = None
            self._pending = []
        for s in slots:
            if s is not dead and s.proc.is_alive():
                s.proc.terminate()
        for s in slots:
            s.proc.join(timeout=5)
        why = BrokenProcessPool(f"worker {dead.name} exited with code {dead.proc.exitcode} "
                                "while the pool was running; the pool is broken")
        for f in futures:
            if not f.done():
                f.set_exception(why)

    # ---- jobs
    def submit(self, job_id: str, payload: dict) -> Future:
        future: Future = Future()
        future.set_running_or_notify_cancel()
        with self._lock:
            if self._broken or not self._slots or self._closed:
                raise BrokenProcessPool("the pool is not running")
            slot = next((s for s in self._slots if s.job is None), None)
            if slot is None:
                self._pending.append((job_id, payload, future))
                return future
            slot.job = (job_id, future)
        self._send(slot, job_id, payload, future)
        return future

    def _send(self, slot: _Slot, job_id: str, payload: dict, future: Future) -> None:
        try:
            slot.conn.send((job_id, payload))  # pickled here, straight into the worker's pipe
        except (OSError, ValueError):
            pass  # the worker died: the reader sees its end and fails this job with the pool
        except Exception as exc:  # noqa: BLE001 - unpicklable payload: this job only
            with self._lock:
                if slot.job is not None and slot.job[0] == job_id:
                    slot.job = None
            if not future.done():
                future.set_exception(exc)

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

    def _stop_reader(self) -> None:
        reader, wake = self._reader, getattr(self, "_wake", None)
        if reader is not None and reader is not threading.current_thread():
            if wake is not None:
                with contextlib.suppress(OSError, ValueError):
                    wake.send(None)
            reader.join(timeout=10)
        if wake is not None:
            wake.close()
        self._reader = self._wake = None

    def rebuild(self) -> None:
        """Replace a broken pool with a fresh, warmed one (blocking)."""
        with self._lock:
            old, self._slots = self._slots, []
            self.ready = False
        self._stop_reader()
        self._stop_slots(old)
        self.restarts += 1
        if not self._closed:
            self._spawn()

    @staticmethod
    def _stop_slots(slots: list[_Slot]) -> None:
        for s in slots:
            if s.proc.is_alive():
                s.proc.terminate()  # running jobs would otherwise finish first
        for s in slots:
            s.proc.join(timeout=5)
            if s.proc.is_alive():
                s.proc.kill()
                s.proc.join(timeout=5)
            s.conn.close()

    def shutdown(self) -> None:
        self._closed = True
        self.ready = False
        with self._lock:
            slots, self._slots = self._slots, []
            futures = [s.job[1] for s in slots if s.job is not None]
            futures += [f for _, _, f in self._pending]
            self._pending = []
        self._stop_reader()
        self._stop_slots(slots)
        for f in futures:
            if not f.done():
                f.set_exception(BrokenProcessPool("the pool was shut down"))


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
