"""Queue, dispatch, state machine, retries, idempotency and metrics of jobs.

A job is ``queued`` until a worker picks it up (``running``, ``worker`` recorded), then
``succeeded`` | ``failed`` | ``cancelled``.  The queue lives in SQLite, so a restarted service
finds every job it had; the dispatcher hands at most ``executor.capacity`` jobs to the
executor at a time, so a queued job can always be cancelled without touching a worker.
A worker that dies takes only its own job down: the pool is rebuilt and that job retried
until ``max_attempts`` runs, then failed.  The service computes no geometry; validation
here calls the pipeline's own parsers.
"""

from __future__ import annotations

import asyncio
import logging
import math
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any

from hullskel.service.json_input import nonfinite_errors
from hullskel.service.metrics import Metrics
from hullskel.service.models import TERMINAL
from hullskel.service.previews import save_preview, want_preview
from hullskel.service.problems import ProblemError, invalid
from hullskel.service.settings import Settings
from hullskel.service.store import (
    IdempotencyConflict,
    StorageError,
    Store,
    StoreBusy,
    now_rfc3339,
)
from hullskel.service.submission import (
    MAX_JOB_PIXELS,
    STAGED_MAX_BYTES,
    Submission,
    check_image,
    check_png,
    request_hash,
)
from hullskel.worker.executors import Executor
from hullskel.worker.io.jsonenc import (
    dumps_compact as dumps,  # the encoding the workers use for results
)
from hullskel.worker.stages import STAGE_WEIGHT

log = logging.getLogger("hullskel.jobs")

#: Succeeded results kept in memory for :meth:`JobManager.just_done` (one per worker would do).
JUST_DONE_KEPT = 64


# --------------------------------------------------------------------------- manager


@dataclass
class _Running:
    future: Any = None
    worker: str | None = None
    stage: str = "queued"
    stage_since: float = 0.0
    progress: float = 0.0
    written: float = 0.0
    started: float | None = None


class JobManager:
    """Owns the executor, the dispatcher thread and the long-poll events of one app."""

    def __init__(self, settings: Settings, store: Store, executor: Executor):
        self.settings = settings
        self.store = store
        self.executor = executor
        self.metrics = Metrics(store, self.queue_depth)
        self._cond = threading.Condition()
        self._inflight: dict[str, _Running] = {}
        # Jobs whose outcome is in but whose ending is not stored yet: their row may still
        # say 'queued' (the 'started' write lost or late), so the dispatcher must skip them.
        self._finishing: set[str] = set()
        self._broken: list[tuple[str, _Running]] = []
        self._stopping = False
        # Set by stop() first: no new dispatches while the running jobs are let finish.
        self._draining = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._waiters: dict[str, asyncio.Event] = {}
        self._avg_job_s = 2.0
        self._queued = 0
        self._thread: threading.Thread | None = None
        self.start_error: str | None = None
        # Set by the app: a job's params as it goes to a worker (a take frame's fit start
        # from the frames done by then, ``takes.dispatch_params(job_id, params, just_done)``);
        # the stored ones stay.
        self.dispatch_params: Any = None
        # The latest succeeded outcomes' results (JSON text or dict), kept from the moment
        # the worker answers: the next job is dispatched before the result is stored, and a
        # take's next frame wants the joints of the one just done.
        self._just_done: dict[str, Any] = {}
        # Results that could not be stored (disk full, read-only): retried, never dropped.
        self._unstored: dict[str, tuple[_Running, dict, float]] = {}
        # Inputs of jobs submitted by this process, kept in memory once they are on disk so
        # the dispatcher need not read them back (bounded; anything else is read from disk).
        self._staged: dict[str, tuple[dict, dict, dict[str, bytes], bytes | None, str | None]] = {}
        # Round robin across tenants: the dispatch count at which each tenant was last served.
        self._served: dict[str | None, int] = {}
        self._dispatches = 0
        self._staged_bytes = 0

    def just_done(self, job_id: str) -> Any:
        """A recently succeeded job's result (JSON text or dict) while it may not be stored
        yet, else None (read the store)."""
        with self._cond:
            return self._just_done.get(job_id)

    # ------------------------------------------------------------------ lifecycle
    @property
    def ready(self) -> bool:
        return bool(self.executor.ready) and not (self._stopping or self._draining)

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        requeued, cancelled = self.store.recover()
        if requeued or cancelled:
            log.info("recovered after restart: %d jobs requeued, %d cancelled", requeued, cancelled)
        self._queued = self.store.count_by_status()["queued"]
        self.store.storage_problem(self.settings.min_free_bytes)  # a first finding for submits
        self._thread = threading.Thread(target=self._run, name="hullskel-dispatch", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Drain, then stop: nothing new is dispatched, the running jobs get up to
        ``settings.drain_s`` to finish and store their results (a deploy or ``podman stop``
        then costs no recomputation), and whatever still runs after that is stopped and left
        ``running`` in the store, so the next start requeues it, as after a crash. Queued jobs
        stay queued."""
        with self._cond:
            self._draining = True
            self._cond.notify_all()
            running = len(self._inflight)
            deadline = time.monotonic() + self.settings.drain_s
            if running:
                log.info(
                    "draining: %d running jobs get up to %.0f s to finish",
                    running,
                    self.settings.drain_s,
                )
            while self._inflight or self._finishing:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(timeout=min(left, 0.5))
            left_running = len(self._inflight)
            self._stopping = True
            self._cond.notify_all()
        if left_running:
            log.warning(
                "stopping with %d jobs still running: they run again at the next start",
                left_running,
            )
        elif running:
            log.info("drained: every running job finished")
        try:
            self.executor.shutdown()
        except Exception:  # noqa: BLE001
            log.exception("executor shutdown failed")
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _run(self) -> None:
        try:
            self.executor.start(self._on_progress)
        except Exception as exc:  # noqa: BLE001 - readiness stays 503 and says why
            self.start_error = f"{type(exc).__name__}: {exc}"
            log.exception("executor failed to start")
            return
        while not self._stopping:
            try:
                self._dispatch_once()
            except Exception:  # noqa: BLE001 - a busy/full store must not end dispatching
                log.exception("dispatcher error; retrying in 1 s")
                time.sleep(1.0)

    def _dispatch_once(self) -> None:
        with self._cond:
            while not self._stopping and (
                self._draining  # stop() is letting the running jobs finish: dispatch nothing
                or (
                    not self._broken
                    and (len(self._inflight) >= self.executor.capacity or not self.executor.ready)
                )
            ):
                self._cond.wait(timeout=1.0)
            if self._stopping:
                return
            broken = bool(self._broken)
        if broken:
            self._recover_pool()
            return
        if self._unstored:
            self._store_unstored()
        with self._cond:
            busy = set(self._inflight) | self._finishing | set(self._unstored)
        picked = self.store.next_queued(busy, self._served)
        if picked is None:
            with self._cond:
                self._cond.wait(timeout=0.5)
            return
        job_id, tenant = picked
        self._dispatches += 1
        self._served[tenant] = self._dispatches
        self._dispatch(job_id)

    def _stage(self, job_id: str, inputs: tuple) -> None:
        size = sum(map(len, inputs[2].values())) + len(inputs[3] or b"")
        with self._cond:
            if self._staged_bytes + size > STAGED_MAX_BYTES:
                return
            self._staged[job_id] = inputs
            self._staged_bytes += size

    def _unstage(self, job_id: str) -> tuple | None:
        with self._cond:
            inputs = self._staged.pop(job_id, None)
            if inputs is not None:
                self._staged_bytes -= sum(map(len, inputs[2].values())) + len(inputs[3] or b"")
        return inputs

    def _dispatch(self, job_id: str) -> None:
        try:
            staged = self._unstage(job_id)
            if staged is not None:  # already on disk (create_job wrote it before the 202)
                rig, params, pngs, volume, source_job = staged
            else:  # submitted before a restart, or too big to keep in memory
                rig, params, pngs, volume, source_job = self.store.dispatch_inputs(job_id)
            if source_job and volume is None:
                volume = self.store.volume_path(source_job).read_bytes()
        except (OSError, IndexError) as exc:
            self._fail(
                job_id, 500, "Job inputs lost", f"{type(exc).__name__}: {exc}", "inputs-lost"
            )
            return
        if self.dispatch_params is not None:
            try:
                params = self.dispatch_params(job_id, params, self.just_done)
            except Exception:  # noqa: BLE001 - a missing extra start must not fail the job
                log.exception("dispatch params failed", extra={"job_id": job_id})
        payload = {
            "kind": params.get("kind", "full"),
            "rig": rig,
            # params.segmentation (set by validate only with images): the blobs are images
            "silhouettes": {} if params.get("segmentation") else pngs,
            "images": pngs if params.get("segmentation") else None,
            "params": params,
            "volume": volume,
            "want_preview": want_preview(params),
        }
        running = _Running(stage_since=time.monotonic())
        with self._cond:
            self._inflight[job_id] = running
        try:
            running.future = self.executor.submit(job_id, payload)
        except Exception as exc:  # noqa: BLE001 - a broken pool: rebuild, then retry the job
            with self._cond:
                self._inflight.pop(job_id, None)
                if self.executor.is_worker_death(exc):
                    self._broken.append((job_id, _Running()))
                self._cond.notify_all()
            if not self.executor.is_worker_death(exc):
                self._fail(
                    job_id, 500, "Executor error", f"{type(exc).__name__}: {exc}", "executor-error"
                )
            return
        running.future.add_done_callback(lambda f: self._on_done(job_id, f))

    # ------------------------------------------------------------------ worker events
    def _on_progress(self, event: Any) -> None:
        with self._cond:
            running = self._inflight.get(event.job_id)
        if running is None:
            return
        now = time.monotonic()
        if event.stage == "started":
            running.worker, running.started = event.worker, event.at
            running.stage, running.stage_since = "started", now
            job = self.store.get_job(event.job_id)
            first = "field" if job and job["kind"] == "skeleton" else "carving"
            if self.store.update_job(
                event.job_id,
                ("queued",),
                status="running",
                stage=first,
                progress=0.0,
                started_at=now_rfc3339(event.at),
                worker=event.worker,
                attempts=(job or {}).get("attempts", 0) + 1,
            ):
                self._queued = max(0, self._queued - 1)
                self.metrics.queue_wait.observe(max(0.0, event.at - _parse_ts(job["created_at"])))
                log.info("job started", extra={"job_id": event.job_id, "worker": event.worker})
            return
        if event.stage == "done":  # the outcome follows at once and stores stage 'done' itself
            return
        fraction = max(running.progress, min(1.0, float(event.fraction)))
        if event.stage != running.stage:
            if running.stage not in ("queued", "started"):
                self.metrics.stage_seconds.labels(running.stage).observe(now - running.stage_since)
            running.stage, running.stage_since = event.stage, now
        elif fraction - running.written < 0.05:
            return
        running.progress = running.written = fraction
        if event.stage in STAGE_WEIGHT:
            self.store.update_job(
                event.job_id, ("running",), stage=event.stage, progress=round(fraction, 4)
            )

    def _on_done(self, job_id: str, future: Any) -> None:
        with self._cond:
            running = self._inflight.pop(job_id, None) or _Running()
            if self._stopping:
                return  # left 'running' in the store: the next start requeues it
            self._finishing.add(job_id)  # out of capacity, not yet out of the dispatcher's way
        try:
            self._on_outcome(job_id, running, future)
        finally:
            with self._cond:
                self._finishing.discard(job_id)
                self._cond.notify_all()  # a draining stop() waits for this

    def _on_outcome(self, job_id: str, running: _Running, future: Any) -> None:
        with self._cond:
            try:
                outcome = future.result()
            except BaseException as exc:  # noqa: BLE001
                if self.executor.is_worker_death(exc):
                    self._broken.append((job_id, running))
                    self._cond.notify_all()
                    return
                outcome = {
                    "ok": False,
                    "error": {
                        "kind": "internal",
                        "step": "",
                        "loc": [],
                        "detail": f"{type(exc).__name__}: {exc}",
                    },
                }
            if outcome.get("ok"):
                # the JSON text as it is, or of a result dict only its joints: such a dict
                # also carries the volume and preview blobs, not to be held 64 times over
                done = outcome.get("result_json")
                if done is None and isinstance(outcome.get("result"), dict):
                    done = {"joints": outcome["result"].get("joints")}
                if done is not None:
                    self._just_done[job_id] = done
                while len(self._just_done) > JUST_DONE_KEPT:
                    self._just_done.pop(next(iter(self._just_done)))
            self._cond.notify_all()
        try:
            self._finish(job_id, running, outcome)
        except (StorageError, StoreBusy) as exc:
            # Keep the outcome and try again: the job ran, its result must not be lost.
            self.metrics.storage_errors.inc()
            log.error("result not stored, will retry: %s", exc, extra={"job_id": job_id})
            with self._cond:
                self._unstored[job_id] = (running, outcome, time.monotonic())
                self._cond.notify_all()
        except Exception:  # noqa: BLE001 - never lose the dispatcher to one bad result
            log.exception("finishing job failed", extra={"job_id": job_id})
            self._fail(
                job_id, 500, "Result not stored", "the result could not be stored", "internal"
            )

    def _store_unstored(self) -> None:
        """Retry storing finished jobs; past ``storage_retry_s`` fail them with the reason."""
        for job_id, (running, outcome, since) in list(self._unstored.items()):
            try:
                if time.monotonic() - since > self.settings.storage_retry_s:
                    why = (
                        self.store.storage_problem(self.settings.min_free_bytes) or "storage error"
                    )
                    self._fail(
                        job_id,
                        507,
                        "Result not stored",
                        f"the job ran but its result could not be stored: {why}",
                        "storage-unavailable",
                    )
                else:
                    self._finish(job_id, running, outcome)
            except (StorageError, StoreBusy):
                continue
            except Exception:  # noqa: BLE001
                log.exception("finishing job failed", extra={"job_id": job_id})
            with self._cond:
                self._unstored.pop(job_id, None)
            log.info("stored a result that had waited for storage", extra={"job_id": job_id})
        if self._unstored:
            with self._cond:
                self._cond.wait(timeout=1.0)

    def unstored(self) -> int:
        return len(self._unstored)

    def _finish(self, job_id: str, running: _Running, outcome: dict) -> None:
        now = time.monotonic()
        if running.stage not in ("queued", "started"):
            self.metrics.stage_seconds.labels(running.stage).observe(now - running.stage_since)
        extra = {}
        if outcome.get("worker"):
            extra["worker"] = outcome["worker"]
        if outcome.get("started_at"):
            extra["started_at"] = now_rfc3339(outcome["started_at"])
            elapsed = time.time() - outcome["started_at"]
            self.metrics.job_seconds.observe(elapsed)
            self._avg_job_s = 0.8 * self._avg_job_s + 0.2 * elapsed
        job = self.store.get_job(job_id)
        if job is None:
            return
        if job["status"] == "queued":  # it ended before its 'started' event was handled
            self._queued = max(0, self._queued - 1)
            if outcome.get("worker"):
                extra["attempts"] = job["attempts"] + 1
        if outcome["ok"] and not job["cancel_requested"]:
            if "result_json" in outcome:  # serialised once, in the worker (run_task_json)
                text, blobs = outcome["result_json"], outcome.get("result_blobs") or {}
            else:
                blobs = dict(outcome["result"])
                text = None
            volume = blobs.pop("volume_npz", None)
            preview = blobs.pop("preview_png", None)
            if text is None:
                text = dumps(blobs)
            if isinstance(preview, bytes):
                save_preview(self.store.data_dir, job_id, preview)
            done = self.store.finish_job(
                job_id, "succeeded", result=text, volume=volume, stage="done", progress=1.0, **extra
            )
            status = "succeeded"
            if done:
                self._ended(job_id, status, text)
                return
        elif job["cancel_requested"] or outcome["error"]["kind"] == "cancelled":
            done = self.store.finish_job(job_id, "cancelled", **extra)
            status = "cancelled"
        else:
            err = outcome["error"]
            if err["kind"] == "input":
                problem = ProblemError(
                    422,
                    "Invalid input",
                    err["detail"],
                    slug="invalid-input",
                    errors=[{"loc": err.get("loc") or [], "msg": err["detail"]}],
                    step=err["step"],
                ).body()
            elif err["kind"] == "pipeline":
                no_body = err["step"] == "carving"
                problem = ProblemError(
                    422,
                    "No body found" if no_body else "Pipeline failed",
                    err["detail"],
                    slug="no-body" if no_body else "pipeline-failed",
                    step=err["step"],
                ).body()
            else:
                problem = ProblemError(
                    500, "Internal error", err["detail"], slug="internal", step=err.get("step", "")
                ).body()
            done = self.store.finish_job(job_id, "failed", error=problem, **extra)
            status = "failed"
        if done:
            self._ended(job_id, status)

    def _fail(self, job_id: str, status: int, title: str, detail: str, slug: str) -> None:
        job = self.store.get_job(job_id)
        if job is not None and job["status"] == "queued":
            self._queued = max(0, self._queued - 1)
        problem = ProblemError(status, title, detail, slug=slug).body()
        if self.store.finish_job(job_id, "failed", error=problem):
            self._ended(job_id, "failed")

    def _ended(self, job_id: str, status: str, result_text: str | None = None) -> None:
        self._wake(job_id, result_text)  # long-polls answer now; the bookkeeping can follow
        self.store.drop_inputs(job_id)
        self._unstage(job_id)
        self.executor.forget(job_id)
        self.metrics.finished.labels(status).inc()
        log.info("job %s", status, extra={"job_id": job_id})

    def _recover_pool(self) -> None:
        """A worker died: wait for the pool's other jobs to fail too, blame, rebuild, requeue."""
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with self._cond:
                if not self._inflight:
                    break
            time.sleep(0.05)
        time.sleep(0.2)  # let the last 'started' events drain
        with self._cond:
            broken, self._broken = self._broken, []
        blamed = {jid for jid, r in broken if r.worker and self._died_by_itself(r.worker)}
        if not blamed:  # cannot tell which: every job that had started is suspect
            blamed = {jid for jid, r in broken if r.worker}
        if not blamed:  # not even that (events lost): all of them, so no job loops forever
            blamed = {jid for jid, _ in broken if jid}
        log.warning("worker died; rebuilding the pool (jobs %s suspected)", sorted(blamed))
        self.metrics.worker_restarts.inc()
        for job_id, _ in broken:
            job = self.store.get_job(job_id)
            if job is None or job["status"] in TERMINAL:
                continue
            if job["cancel_requested"]:
                if self.store.finish_job(job_id, "cancelled"):
                    self._ended(job_id, "cancelled")
                continue
            if job_id in blamed and job["attempts"] >= self.settings.max_attempts:
                self._fail(
                    job_id,
                    500,
                    "Worker died",
                    f"the worker process died while running this job, "
                    f"{job['attempts']} times; it was not retried again",
                    "worker-died",
                )
                continue
            if job_id in blamed and job["status"] == "queued":
                # It never reported its start, yet it was the one running: count the run.
                self.store.update_job(job_id, ("queued",), attempts=job["attempts"] + 1)
                if job["attempts"] + 1 >= self.settings.max_attempts:
                    self._fail(
                        job_id,
                        500,
                        "Worker died",
                        "the worker process died while running this job, "
                        f"{job['attempts'] + 1} times; it was not retried again",
                        "worker-died",
                    )
                continue
            if job["status"] == "running":
                attempts = job["attempts"] if job_id in blamed else max(0, job["attempts"] - 1)
                if self.store.update_job(
                    job_id,
                    ("running",),
                    status="queued",
                    stage="queued",
                    progress=0.0,
                    started_at=None,
                    worker=None,
                    attempts=attempts,
                ):
                    self._queued += 1
                if job_id in blamed:
                    self.metrics.retries.inc()
                    log.warning("job requeued after its worker died", extra={"job_id": job_id})
        try:
            self.executor.rebuild()
        except Exception:  # noqa: BLE001
            log.exception("pool rebuild failed; retrying in 1 s")
            time.sleep(1.0)
            with self._cond:
                self._broken.append(("", _Running()))

    def _died_by_itself(self, worker: str) -> bool:
        code = self.executor.exit_code(worker)
        return code is not None and code != -signal.SIGTERM

    def _wake(self, job_id: str, result_text: str | None = None) -> None:
        """Wake the long-polls of a job that ended, handing them its final row (and result
        text) so they answer on the event loop without another thread hop and read."""
        if self._loop is None:
            return
        final = None
        if job_id in self._waiters:  # a dict read from this thread: at worst a needless read
            try:
                job = self.store.get_job(job_id)
            except (StorageError, StoreBusy):
                job = None  # the waiters read it themselves
            succeeded = job is not None and job["status"] == "succeeded"
            if job is not None and job["status"] in TERMINAL and (result_text or not succeeded):
                final = (job, result_text if succeeded else None)

        def wake() -> None:
            ev = self._waiters.pop(job_id, None)
            if ev is not None:
                ev.final = final  # type: ignore[attr-defined]
                ev.set()

        try:
            self._loop.call_soon_threadsafe(wake)
        except RuntimeError:  # loop closed at shutdown
            pass

    # ------------------------------------------------------------------ API operations
    def queue_depth(self) -> int:
        return self._queued

    def retry_after(self, ahead: int | None = None) -> int:
        ahead = self._queued if ahead is None else ahead
        est = self._avg_job_s * (ahead / max(1, self.executor.capacity) + 1)
        return int(min(120, max(1, math.ceil(est))))

    def validate(
        self, sub: Submission, tenant: str | None = None
    ) -> tuple[str, dict, dict, dict[str, bytes], bytes | None, str | None]:
        """(kind, rig dict, params, pngs, volume, source job) or a 4xx ProblemError.

        Rigs and carve jobs of other tenants do not exist here (same message as unknown ids).
        """
        from hullskel.worker.hull.camera import MAX_CAMERAS, RigError
        from hullskel.worker.io.rig_cache import parse_rig_cached
        from hullskel.worker.params import InputError, keypoint_camera_errors, parse_params

        errors = list(sub.errors)
        for what, parts in (("silhouettes", sub.pngs), ("images", sub.images)):
            if len(parts) > MAX_CAMERAS:
                raise invalid(
                    [{"loc": [what], "msg": f"at most {MAX_CAMERAS} {what}, got {len(parts)}"}]
                )
        params = sub.params if sub.params is not None else {}
        kind = "full"
        try:
            kind = parse_params(params).kind
        except InputError as exc:
            errors.append({"loc": exc.loc, "msg": exc.detail})
        except (TypeError, ValueError, OverflowError) as exc:
            errors.append({"loc": ["params"], "msg": f"invalid: {exc}"})
        source_job = None
        volume = sub.volume
        rig_dict = sub.rig
        if sub.volume_job_id is not None:
            src = self.store.get_job(sub.volume_job_id, tenant)
            if src is None or src["kind"] != "carve":
                errors.append({"loc": ["volume_job_id"], "msg": "no carve job with this id"})
            elif src["status"] in ("queued", "running"):
                raise ProblemError(
                    409,
                    "Volume not ready",
                    f"carve job {sub.volume_job_id} is {src['status']}",
                    slug="not-ready",
                )
            elif not src["has_volume"]:
                errors.append(
                    {
                        "loc": ["volume_job_id"],
                        "msg": f"carve job {sub.volume_job_id} has no volume ({src['status']})",
                    }
                )
            else:
                source_job = sub.volume_job_id
                if rig_dict is None and sub.rig_id is None:
                    rig_dict = self.store.job_rig(source_job)
        if sub.rig_id is not None:
            if rig_dict is not None and sub.volume_job_id is None:
                errors.append({"loc": ["rig"], "msg": "give rig or rig_id, not both"})
            stored = self.store.get_rig(sub.rig_id, tenant)
            if stored is None:
                errors.append({"loc": ["rig_id"], "msg": f"no rig with id {sub.rig_id!r}"})
            else:
                stored.pop("id"), stored.pop("created_at")
                rig_dict = stored
        rig = None
        if rig_dict is None:
            if not any(e["loc"][:1] in (["rig"], ["rig_id"]) for e in errors):
                errors.append({"loc": ["rig"], "msg": "a rig or rig_id is required"})
        else:
            try:
                rig = parse_rig_cached(rig_dict)
            except RigError as exc:
                errors.extend({"loc": ["rig", *e["loc"]], "msg": e["msg"]} for e in exc.errors)
        if not errors:  # NaN/inf where the validators do not look (extra fields)
            errors += nonfinite_errors(rig_dict, ["rig"]) + nonfinite_errors(params, ["params"])
        params, image_errors = self._image_params(sub, params, kind)
        errors += image_errors
        part = "images" if sub.images else "silhouettes"
        pngs = sub.images or sub.pngs
        if kind == "skeleton":
            pngs = {}
            if (
                volume is None
                and source_job is None
                and not any(e["loc"][:1] == ["volume_job_id"] for e in errors)
            ):
                errors.append(
                    {
                        "loc": ["volume"],
                        "msg": "a skeleton job needs a volume (.npz) or volume_job_id",
                    }
                )
            if volume is not None:
                from hullskel.worker.io.volume import volume_from_npz

                try:
                    volume_from_npz(volume)
                except InputError as exc:
                    errors.append({"loc": exc.loc, "msg": exc.detail})
        elif rig is not None:
            pixels = sum(c.width * c.height for c in rig.cameras)
            if pixels > MAX_JOB_PIXELS:
                errors.append(
                    {
                        "loc": ["rig", "cameras"],
                        "msg": f"{pixels / 2**20:.0f} Mpx of silhouettes in one job; at "
                        f"most {MAX_JOB_PIXELS // 2**20} Mpx",
                    }
                )
            names = set(rig.names)
            if isinstance(params, dict):  # 2-D keypoints name the rig's cameras too
                errors += keypoint_camera_errors(params.get("keypoints"), names)
            for name in sorted(set(pngs) - names):
                errors.append({"loc": [part, name], "msg": f"no camera named {name!r} in the rig"})
            for cam in rig.cameras:
                if cam.name not in pngs:
                    errors.append(
                        {"loc": [part, cam.name], "msg": f"no {part[:-1]} for camera {cam.name!r}"}
                    )
                    continue
                if sub.images:  # JPEG/PNG frames: the size from the header, nothing decoded
                    why = check_image(pngs[cam.name], cam.width, cam.height)
                else:
                    why = check_png(pngs[cam.name], cam.width, cam.height, [part, cam.name])
                if why:
                    errors.append({"loc": [part, cam.name], "msg": why})
        if errors:
            raise invalid(errors)
        assert isinstance(rig_dict, dict)
        return kind, rig_dict, params, pngs, volume, source_job

    @staticmethod
    def _image_params(sub: Submission, params: Any, kind: str) -> tuple[Any, list[dict]]:
        """(params, errors) for ``params.segmentation`` and image parts: images imply
        segmentation (stored normalised, which is how the dispatcher knows the blobs are
        images); segmentation without images, images with silhouettes, with a skeleton job
        or with ``segmentation: false`` are refused; without the video extra, a 422 naming it."""
        from hullskel.worker.params import InputError
        from hullskel.worker.takes.image_input import parse_segmentation, video_extra_problem

        errors: list[dict] = []
        given = params.get("segmentation") if isinstance(params, dict) else None
        try:
            seg = parse_segmentation(given)
        except InputError as exc:
            return params, [{"loc": exc.loc, "msg": exc.detail}]
        if not sub.images:
            if seg is not None:
                errors.append(
                    {
                        "loc": ["params", "segmentation"],
                        "msg": "needs images (image parts) instead of silhouettes",
                    }
                )
            return params, errors
        if sub.pngs:
            errors.append({"loc": ["images"], "msg": "send silhouettes or images, not both"})
        if kind == "skeleton":
            errors.append({"loc": ["images"], "msg": "a skeleton job takes a volume, not images"})
        if given is False:
            errors.append(
                {
                    "loc": ["params", "segmentation"],
                    "msg": "images need segmentation: true, an object, or leave it out",
                }
            )
        if errors:
            return params, errors
        why = video_extra_problem()
        if why is not None:
            raise invalid([{"loc": ["images"], "msg": why}])
        return {**(params if isinstance(params, dict) else {}), "segmentation": seg or True}, []

    def storage_problem(self) -> str | None:
        """Why jobs cannot be stored now, or None (probed at most once a second)."""
        why = self.store.storage_problem(self.settings.min_free_bytes)
        if why is None and self._unstored:
            why = f"{len(self._unstored)} finished job(s) wait for storage to store their result"
        return why

    def submit(self, sub: Submission, tenant: str | None = None) -> tuple[dict, bool]:
        """Validate and queue; (job, replayed).  4xx ProblemError on bad input or full queue,
        503 when storage cannot take the job (full or read-only data dir or database)."""
        tenant = tenant if tenant is not None else sub.tenant
        kind, rig, params, pngs, volume, source_job = self.validate(sub, tenant)
        digest = request_hash(kind, rig, sub.rig_id, params, pngs, volume, source_job)
        key = sub.idempotency_key
        if key is not None and tenant is not None:
            key = f"{tenant}:{key}"  # one tenant's key never replays another's job
        if key is not None:
            existing = self.store.job_by_key(key)
            if existing is not None:
                return self._replay(existing, digest)
        if self._queued >= self.settings.max_queue:
            self.metrics.rejected.labels("queue_full").inc()
            raise ProblemError(
                429,
                "Queue full",
                f"{self._queued} jobs are queued; try later",
                slug="queue-full",
                headers={"Retry-After": str(self.retry_after())},
            )
        per_tenant = self.settings.max_queue_per_tenant
        if per_tenant is not None and self.store.queued_of(tenant) >= per_tenant:
            self.metrics.rejected.labels("tenant_queue_full").inc()
            raise ProblemError(
                429,
                "Queue full",
                f"you have {per_tenant} jobs queued; try later",
                slug="queue-full",
                headers={"Retry-After": str(self.retry_after(per_tenant))},
            )
        why = self.store.storage_problem(self.settings.min_free_bytes, block=False)
        if why is not None:
            self.metrics.rejected.labels("storage").inc()
            raise StorageError(why)
        params = {**params, "kind": kind}
        try:
            job = self.store.create_job(
                kind=kind,
                rig=rig,
                params=params,
                pngs=pngs,
                volume=volume,
                source_job=source_job,
                idempotency_key=key,
                request_hash=digest,
                tenant=tenant,
            )
        except IdempotencyConflict as exc:
            return self._replay(exc.existing, digest)
        except StorageError:
            self.metrics.rejected.labels("storage").inc()
            self.metrics.storage_errors.inc()
            raise
        self._stage(job["id"], (rig, params, pngs, volume, source_job))
        self._queued += 1
        self.metrics.submitted.inc()
        log.info("job queued", extra={"job_id": job["id"], "kind": kind, "tenant": tenant})
        with self._cond:
            self._cond.notify_all()
        return job, False

    def _replay(self, existing: dict, digest: str) -> tuple[dict, bool]:
        if existing.get("request_hash") != digest:
            raise ProblemError(
                422,
                "Idempotency key reused",
                "this Idempotency-Key was used with a different body",
                slug="idempotency-key-reused",
                errors=[
                    {"loc": ["header", "Idempotency-Key"], "msg": "used with a different body"}
                ],
            )
        existing.pop("request_hash", None)
        return existing, True

    def cancel(self, job_id: str, tenant: str | None = None) -> tuple[dict, bool]:
        """(job, done_now).  Queued: cancelled at once; running: the worker stops at its next stage."""
        job = self.store.get_job(job_id, tenant)
        if job is None:
            raise ProblemError(404, "Not found", f"no job {job_id}", slug="not-found")
        if job["status"] == "cancelled":
            return job, True
        if job["status"] in TERMINAL:
            raise ProblemError(
                409, "Job already finished", f"job {job_id} is {job['status']}", slug="job-finished"
            )
        self.store.update_job(job_id, ("queued", "running"), cancel_requested=1)
        with self._cond:
            inflight = job_id in self._inflight
        if inflight:
            self.executor.cancel(job_id)
            job = self.store.get_job(job_id)
            return job, job["status"] == "cancelled"  # type: ignore[index]
        if self.store.finish_job(job_id, "cancelled"):
            self._queued = max(0, self._queued - 1)
            self._ended(job_id, "cancelled")
        return self.store.get_job(job_id), True  # type: ignore[return-value]

    async def wait(
        self,
        job_id: str,
        timeout: float,
        tenant: str | None = None,
        fetch: Any = None,
        present: Any = None,
    ) -> Any:
        """The job once it is terminal, or after ``timeout`` seconds, whichever first.

        ``fetch(job_id, tenant)`` reads it (default ``store.get_job``); one that returns
        ``(job, extra)`` lets a route read the job and build its answer in one thread hop.
        ``present(job, result_text)``, when given, builds that answer from the final row the
        finishing thread hands over (see :meth:`_wake`), on the loop, with no read at all.
        """
        from starlette.concurrency import run_in_threadpool

        fetch = fetch or self.store.get_job

        def job_of(got: Any) -> dict | None:
            return got[0] if isinstance(got, tuple) else got

        ev = self._waiters.get(job_id)
        if ev is None:
            ev = self._waiters[job_id] = asyncio.Event()
        got = await run_in_threadpool(fetch, job_id, tenant)
        job = job_of(got)
        if job is None or job["status"] in TERMINAL or timeout <= 0:
            if job is None or job["status"] in TERMINAL:
                self._waiters.pop(job_id, None)
            return got
        try:
            await asyncio.wait_for(ev.wait(), timeout)
        except TimeoutError:
            pass
        final = getattr(ev, "final", None) if ev.is_set() else None
        if final is not None and present is not None and tenant in (None, final[0]["tenant"]):
            return present(*final)
        return await run_in_threadpool(fetch, job_id, tenant)


def _parse_ts(text: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()
