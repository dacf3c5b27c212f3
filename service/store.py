"""SQLite (WAL) store for rigs, jobs and results; job inputs and volumes as files.

Layout under the data dir::

    hullskel.sqlite3        rigs, jobs, results
    inputs/<job_id>/        uploaded silhouettes (0.png, 1.png, ... in the job's ``inputs``
                            order) and volume.npz, kept until the job ends
    volumes/<job_id>.npz    carve jobs' volumes (GET /v1/jobs/{id}/volume)

Inputs are written (and renamed into place) before the job's row commits, so a job that
exists always has its inputs; a crash in between leaves only an orphan folder, swept at start.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import threading
import time
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS rigs (
    id TEXT PRIMARY KEY,
    body TEXT NOT NULL,
    created_at TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    kind TEXT NOT NULL,
    status TEXT NOT NULL,
    stage TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    created_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    error TEXT,
    worker TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    idempotency_key TEXT UNIQUE,
    request_hash TEXT,
    rig TEXT NOT NULL,
    params TEXT NOT NULL,
    inputs TEXT NOT NULL DEFAULT '[]',
    has_volume_input INTEGER NOT NULL DEFAULT 0,
    source_job TEXT,
    has_volume INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status, seq);
CREATE TABLE IF NOT EXISTS results (
    job_id TEXT PRIMARY KEY,
    body TEXT NOT NULL
);
"""

ACTIVE = ("queued", "running")
_JOB_COLUMNS = ("id", "kind", "status", "stage", "progress", "created_at", "started_at",
                "finished_at", "error", "worker", "attempts", "cancel_requested", "seq",
                "source_job", "has_volume")


def now_rfc3339(ts: float | None = None) -> str:
    dt = datetime.fromtimestamp(time.time() if ts is None else ts, UTC)
    return dt.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def new_id(prefix: str) -> str:
    # Time-ordered, so ids sort like creation; 80 random bits make guessing pointless.
    return f"{prefix}_{int(time.time() * 1000):012x}{uuid.uuid4().hex[:20]}"


class IdempotencyConflict(Exception):
    def __init__(self, existing: dict[str, Any]):
        self.existing = existing


class Store:
    """Thread-safe (one connection behind a lock; every statement is short)."""

    def __init__(self, data_dir: Path):
        self.data_dir = Path(data_dir)
        self.inputs_dir = self.data_dir / "inputs"
        self.volumes_dir = self.data_dir / "volumes"
        for d in (self.data_dir, self.inputs_dir, self.volumes_dir):
            d.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(self.data_dir / "hullskel.sqlite3", check_same_thread=False,
                                   isolation_level=None, timeout=30)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _q(self, sql: str, args: tuple = ()) -> list[sqlite3.Row]:
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    def _x(self, sql: str, args: tuple = ()) -> int:
        with self._lock:
            return self._db.execute(sql, args).rowcount

    # ------------------------------------------------------------------ rigs
    def put_rig(self, body: dict[str, Any]) -> dict[str, Any]:
        rig_id, created = new_id("rig"), now_rfc3339()
        self._x("INSERT INTO rigs (id, body, created_at) VALUES (?, ?, ?)",
                (rig_id, json.dumps(body), created))
        return {**body, "id": rig_id, "created_at": created}

    def get_rig(self, rig_id: str) -> dict[str, Any] | None:
        rows = self._q("SELECT * FROM rigs WHERE id = ?", (rig_id,))
        if not rows:
            return None
        return {**json.loads(rows[0]["body"]), "id": rows[0]["id"],
                "created_at": rows[0]["created_at"]}

    def delete_rig(self, rig_id: str) -> bool:
        return self._x("DELETE FROM rigs WHERE id = ?", (rig_id,)) > 0

    # ------------------------------------------------------------------ jobs
    def create_job(self, *, kind: str, rig: dict, params: dict, pngs: dict[str, bytes],
                   volume: bytes | None, source_job: str | None,
                   idempotency_key: str | None, request_hash: str | None) -> dict[str, Any]:
        """Insert a queued job and its inputs; raise :class:`IdempotencyConflict` on a reused key."""
        if idempotency_key is not None:
            existing = self.job_by_key(idempotency_key)
            if existing is not None:
                raise IdempotencyConflict(existing)
        job_id = new_id("job")
        names = list(pngs)
        tmp = self.inputs_dir / f".tmp-{job_id}"
        tmp.mkdir(parents=True)
        for i, name in enumerate(names):
            (tmp / f"{i}.png").write_bytes(pngs[name])
        if volume is not None:
            (tmp / "volume.npz").write_bytes(volume)
        os.replace(tmp, self.inputs_dir / job_id)
        try:
            self._x(
                "INSERT INTO jobs (id, kind, status, stage, progress, created_at, rig, params, "
                "inputs, has_volume_input, source_job, idempotency_key, request_hash) "
                "VALUES (?, ?, 'queued', 'queued', 0, ?, ?, ?, ?, ?, ?, ?, ?)",
                (job_id, kind, now_rfc3339(), json.dumps(rig), json.dumps(params),
                 json.dumps(names), int(volume is not None), source_job, idempotency_key,
                 request_hash))
        except sqlite3.IntegrityError:
            self.drop_inputs(job_id)
            existing = self.job_by_key(idempotency_key) if idempotency_key else None
            if existing is None:
                raise
            raise IdempotencyConflict(existing) from None
        return self.get_job(job_id)  # type: ignore[return-value]

    def job_by_key(self, key: str) -> dict[str, Any] | None:
        rows = self._q("SELECT id, request_hash FROM jobs WHERE idempotency_key = ?", (key,))
        if not rows:
            return None
        job = self.get_job(rows[0]["id"])
        assert job is not None
        job["request_hash"] = rows[0]["request_hash"]
        return job

    def _row(self, row: sqlite3.Row) -> dict[str, Any]:
        job = {k: row[k] for k in _JOB_COLUMNS}
        job["error"] = json.loads(job["error"]) if job["error"] else None
        job["cancel_requested"] = bool(job["cancel_requested"])
        job["has_volume"] = bool(job["has_volume"])
        return job

    def get_job(self, job_id: str) -> dict[str, Any] | None:
        cols = ", ".join(_JOB_COLUMNS)
        rows = self._q(f"SELECT {cols} FROM jobs WHERE id = ?", (job_id,))
        return self._row(rows[0]) if rows else None

    def list_jobs(self, status: str | None, limit: int, before_seq: int | None) -> list[dict]:
        cols = ", ".join(_JOB_COLUMNS)
        sql, args = f"SELECT {cols} FROM jobs WHERE 1=1", []
        if status:
            sql += " AND status = ?"
            args.append(status)
        if before_seq is not None:
            sql += " AND seq < ?"
            args.append(before_seq)
        sql += " ORDER BY seq DESC LIMIT ?"
        args.append(limit)
        return [self._row(r) for r in self._q(sql, tuple(args))]

    def job_rig(self, job_id: str) -> dict | None:
        rows = self._q("SELECT rig FROM jobs WHERE id = ?", (job_id,))
        return json.loads(rows[0]["rig"]) if rows else None

    def job_inputs(self, job_id: str) -> tuple[dict, dict, dict[str, bytes], bytes | None]:
        """(rig, params, pngs by camera name, volume npz bytes or None) of a job."""
        rows = self._q("SELECT rig, params, inputs, has_volume_input FROM jobs WHERE id = ?",
                       (job_id,))
        row = rows[0]
        folder = self.inputs_dir / job_id
        pngs = {name: (folder / f"{i}.png").read_bytes()
                for i, name in enumerate(json.loads(row["inputs"]))}
        volume = (folder / "volume.npz").read_bytes() if row["has_volume_input"] else None
        return json.loads(row["rig"]), json.loads(row["params"]), pngs, volume

    def update_job(self, job_id: str, only_if_status: tuple[str, ...] = (), **fields: Any) -> bool:
        """Set ``fields`` on the job, only while its status is in ``only_if_status`` if given."""
        if "error" in fields and fields["error"] is not None:
            fields["error"] = json.dumps(fields["error"])
        sets = ", ".join(f"{k} = ?" for k in fields)
        sql, args = f"UPDATE jobs SET {sets} WHERE id = ?", [*fields.values(), job_id]
        if only_if_status:
            sql += f" AND status IN ({', '.join('?' * len(only_if_status))})"
            args.extend(only_if_status)
        return self._x(sql, tuple(args)) > 0

    def finish_job(self, job_id: str, status: str, *, result: str | None = None,
                   error: dict | None = None, volume: bytes | None = None, **fields: Any) -> bool:
        """Move an active job to a terminal status (result body is JSON text); False if it was not active."""
        if volume is not None:
            tmp = self.volumes_dir / f".tmp-{job_id}.npz"
            tmp.write_bytes(volume)
            os.replace(tmp, self.volumes_dir / f"{job_id}.npz")
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                ok = self._db.execute(
                    "UPDATE jobs SET status = ?, finished_at = ?, error = ?, has_volume = ?"
                    + "".join(f", {k} = ?" for k in fields)
                    + " WHERE id = ? AND status IN ('queued', 'running')",
                    (status, now_rfc3339(), json.dumps(error) if error else None,
                     int(volume is not None), *fields.values(), job_id)).rowcount > 0
                if ok and result is not None:
                    self._db.execute("INSERT OR REPLACE INTO results (job_id, body) VALUES (?, ?)",
                                     (job_id, result))
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        if not ok and volume is not None:
            (self.volumes_dir / f"{job_id}.npz").unlink(missing_ok=True)
        return ok

    def result_text(self, job_id: str) -> str | None:
        rows = self._q("SELECT body FROM results WHERE job_id = ?", (job_id,))
        return rows[0]["body"] if rows else None

    def volume_path(self, job_id: str) -> Path:
        return self.volumes_dir / f"{job_id}.npz"

    def drop_inputs(self, job_id: str) -> None:
        shutil.rmtree(self.inputs_dir / job_id, ignore_errors=True)

    def next_queued(self, exclude: set[str], limit: int = 64) -> str | None:
        for row in self._q("SELECT id FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT ?",
                           (limit + len(exclude),)):
            if row["id"] not in exclude:
                return row["id"]
        return None

    def count_by_status(self) -> dict[str, int]:
        counts = dict.fromkeys(("queued", "running", "succeeded", "failed", "cancelled"), 0)
        for row in self._q("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status"):
            counts[row["status"]] = row["n"]
        return counts

    def recover(self) -> tuple[int, int]:
        """After a crash: running jobs go back to the queue (or to cancelled if asked); orphan inputs go."""
        cancelled = self._x(
            "UPDATE jobs SET status = 'cancelled', finished_at = ? "
            "WHERE status IN ('queued', 'running') AND cancel_requested = 1", (now_rfc3339(),))
        requeued = self._x(
            "UPDATE jobs SET status = 'queued', stage = 'queued', progress = 0, "
            "started_at = NULL, worker = NULL WHERE status = 'running'")
        active = {r["id"] for r in self._q("SELECT id FROM jobs WHERE status IN ('queued', 'running')")}
        for folder in self.inputs_dir.iterdir():
            if folder.name not in active:
                shutil.rmtree(folder, ignore_errors=True)
        return requeued, cancelled
