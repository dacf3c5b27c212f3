"""Takes: a sequence of frames of one rig, each frame a job, read back as joint tracks.

A take holds its rig (a copy, so deleting the rig later does not break it), the params
every frame's job starts from, the frame rate, the filter and the segment-length policy.
Frames are ordered by ``slot``: the frame ``index`` when given, else
``round(timestamp * fps)``.  What the take adds on top of its jobs (hullskel.worker.takes.tracks does the
arithmetic; this module stores and orchestrates):

- **left/right consistency**: after the jobs finish, each frame keeps or swaps its leg
  labels and (independently) its arm labels, chosen over the whole take at once
  (``tracks.consistent_left_right``).
- **held segment lengths**: once the first ``hold_segment_lengths`` trusted frames (in slot
  order, skipping failed ones and those whose fit energy is far above the others') have
  succeeded, their median segment lengths (the fit's own where it reports them) are frozen
  and given to every later frame's job as ``params.subject.segment_lengths``.  Frames
  submitted before that ran without them; each frame says whether it had them.
- **previous pose**: a frame gets the joints of the nearest earlier frame (within 0.07 s)
  that has succeeded as ``params.fit_start``, one more start for the body fit: when it is
  sent (:func:`frame_job_params`) or, failing that, when it is dispatched to a worker
  (:func:`dispatch_params`).
- **flagged frames**: a frame whose fit energy is far above the take's, or whose pose jumps
  away from its neighbours', is flagged in the tracks, bridged from the trusted frames around
  it and kept out of the filter (``tracks.take_tracks``).
- **filtering**: an optional zero-phase Butterworth low-pass of each joint coordinate
  (default 6 Hz, order 4, as Pose2Sim/FreeMoCap).

Tables live in the store's SQLite file, used through the store's connection (own
``CREATE TABLE IF NOT EXISTS``).
"""

from __future__ import annotations

import copy
import json
import math
import sqlite3
from typing import Any

import numpy as np
import orjson
from hullskel.service.models import TERMINAL
from hullskel.service.problems import ProblemError, invalid
from hullskel.service.store import Store, new_id, now_rfc3339

SCHEMA = """
CREATE TABLE IF NOT EXISTS takes (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    tenant TEXT,
    rig_id TEXT,
    rig TEXT NOT NULL,
    params TEXT NOT NULL,
    fps REAL NOT NULL,
    filter TEXT,
    hold_after INTEGER NOT NULL,
    segment_lengths TEXT,
    segment_lengths_from TEXT,
    created_at TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS take_frames (
    take_id TEXT NOT NULL,
    slot INTEGER NOT NULL,
    frame_index INTEGER,
    timestamp REAL,
    job_id TEXT NOT NULL,
    held_lengths INTEGER NOT NULL DEFAULT 0,
    joints TEXT,
    fit TEXT,
    created_at TEXT NOT NULL,
    PRIMARY KEY (take_id, slot)
);
CREATE INDEX IF NOT EXISTS take_frames_by_job ON take_frames (job_id);
"""

DEFAULT_FPS = 30.0
DEFAULT_HOLD = 3
HOLD_SEARCH = 3  # succeeded frames looked at, in units of hold_after, for trusted ones
MAX_SLOT = 10_000_000
DEFAULT_FILTER = {"type": "butterworth", "cutoff_hz": 6.0, "order": 4}


class FrameExists(Exception):
    pass


class TakeStore:
    """The take tables, on the :class:`Store`'s own connection and its handling: its lock,
    busy retries (:class:`StoreBusy`) and :class:`StorageError` for a full or read-only
    database, which the app answers with 503 as for jobs.  Made in the app's lifespan."""

    def __init__(self, store: Store):
        self._store = store
        store.executescript(SCHEMA)
        # a database made before frames cached their fit summary gets the column (NULL:
        # not read yet, so the first read fills it from the frame's result)
        columns = {r["name"] for r in store.query("PRAGMA table_info(take_frames)")}
        if "fit" not in columns:
            store.execute("ALTER TABLE take_frames ADD COLUMN fit TEXT")

    def create(
        self,
        *,
        tenant: str | None,
        rig_id: str | None,
        rig: dict,
        params: dict,
        fps: float,
        filter: dict | None,
        hold_after: int,
    ) -> dict:
        take_id = new_id("take")
        self._store.execute(
            "INSERT INTO takes (id, tenant, rig_id, rig, params, fps, filter, hold_after, "
            "created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                take_id,
                tenant,
                rig_id,
                json.dumps(rig),
                json.dumps(params),
                fps,
                json.dumps(filter) if filter else None,
                hold_after,
                now_rfc3339(),
            ),
        )
        return self.get(take_id, tenant)  # type: ignore[return-value]

    def get(self, take_id: str, tenant: str | None) -> dict | None:
        # as the store does: tenant None (auth off) sees every take, a tenant only its own
        rows = self._store.query(
            "SELECT * FROM takes WHERE id = ? AND (? IS NULL OR tenant = ?)",
            (take_id, tenant, tenant),
        )
        if not rows:
            return None
        r = rows[0]
        return {
            "id": r["id"],
            "tenant": r["tenant"],
            "rig_id": r["rig_id"],
            "rig": json.loads(r["rig"]),
            "params": json.loads(r["params"]),
            "fps": r["fps"],
            "filter": json.loads(r["filter"]) if r["filter"] else None,
            "hold_after": r["hold_after"],
            "segment_lengths": json.loads(r["segment_lengths"]) if r["segment_lengths"] else None,
            "segment_lengths_from": json.loads(r["segment_lengths_from"])
            if r["segment_lengths_from"]
            else None,
            "created_at": r["created_at"],
        }

    def delete(self, take_id: str, tenant: str | None) -> bool:
        def delete(db: sqlite3.Connection) -> bool:
            n = db.execute(
                "DELETE FROM takes WHERE id = ? AND (? IS NULL OR tenant = ?)",
                (take_id, tenant, tenant),
            ).rowcount
            if n:
                db.execute("DELETE FROM take_frames WHERE take_id = ?", (take_id,))
            return n > 0

        return self._store.transaction(delete)

    def frames(self, take_id: str) -> list[dict]:
        return [
            dict(r)
            for r in self._store.query(
                "SELECT slot, frame_index, timestamp, job_id, held_lengths, joints, fit, "
                "created_at FROM take_frames WHERE take_id = ? ORDER BY slot",
                (take_id,),
            )
        ]

    def frame_by_job(self, take_id: str, job_id: str) -> dict | None:
        rows = self._store.query(
            "SELECT * FROM take_frames WHERE take_id = ? AND job_id = ?", (take_id, job_id)
        )
        return dict(rows[0]) if rows else None

    def frames_between(self, take_id: str, first: int, last: int) -> list[dict]:
        """The take's frames in slots ``first..last``, the latest first."""
        return [
            dict(r)
            for r in self._store.query(
                "SELECT * FROM take_frames WHERE take_id = ? AND slot BETWEEN ? AND ? "
                "ORDER BY slot DESC",
                (take_id, first, last),
            )
        ]

    def take_of_job(self, job_id: str) -> dict | None:
        """``{id, fps, slot}`` of the take frame a job computes, None for a job of no take."""
        rows = self._store.query(
            "SELECT t.id AS id, t.fps AS fps, f.slot AS slot FROM take_frames f "
            "JOIN takes t ON t.id = f.take_id WHERE f.job_id = ?",
            (job_id,),
        )
        return dict(rows[0]) if rows else None

    def has_slot(self, take_id: str, slot: int) -> bool:
        return bool(
            self._store.query(
                "SELECT 1 FROM take_frames WHERE take_id = ? AND slot = ?", (take_id, slot)
            )
        )

    def next_slot(self, take_id: str) -> int:
        rows = self._store.query(
            "SELECT MAX(slot) AS m FROM take_frames WHERE take_id = ?", (take_id,)
        )
        return 0 if rows[0]["m"] is None else rows[0]["m"] + 1

    def add_frame(
        self,
        take_id: str,
        slot: int,
        index: int | None,
        timestamp: float | None,
        job_id: str,
        held: bool,
    ) -> None:
        try:
            self._store.execute(
                "INSERT INTO take_frames (take_id, slot, frame_index, timestamp, job_id, "
                "held_lengths, created_at) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (take_id, slot, index, timestamp, job_id, int(held), now_rfc3339()),
            )
        except sqlite3.IntegrityError:
            raise FrameExists() from None

    def frame_at(self, take_id: str, slot: int) -> dict | None:
        rows = self._store.query(
            "SELECT * FROM take_frames WHERE take_id = ? AND slot = ?", (take_id, slot)
        )
        return dict(rows[0]) if rows else None

    def job_params(self, job_id: str) -> dict:
        """The params a frame's job was submitted with (the store's ``jobs`` row; the job
        views leave them out)."""
        rows = self._store.query("SELECT params FROM jobs WHERE id = ?", (job_id,))
        return json.loads(rows[0]["params"]) if rows else {}

    def set_joints(self, take_id: str, slot: int, joints: Any, fit: dict | None = None) -> None:
        """Cache a succeeded frame's joints and its fit summary (``{}``: the result had none)."""
        self._store.execute(
            "UPDATE take_frames SET joints = ?, fit = ? WHERE take_id = ? AND slot = ?",
            (json.dumps(joints), json.dumps(fit or {}), take_id, slot),
        )

    def hold_lengths(self, take_id: str, lengths: dict, from_slots: list[int]) -> bool:
        return (
            self._store.execute(
                "UPDATE takes SET segment_lengths = ?, segment_lengths_from = ? "
                "WHERE id = ? AND segment_lengths IS NULL",
                (json.dumps(lengths), json.dumps(from_slots), take_id),
            )
            > 0
        )


# --------------------------------------------------------------------------- validation


def _number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def parse_filter(value: Any, fps: float, errors: list) -> dict | None:
    """``None``/``true``: the default Butterworth; ``false``: none; a dict: checked."""
    if value is False or value == "none":
        return None
    if value is None or value is True:
        value = {}
    if not isinstance(value, dict):
        errors.append({"loc": ["filter"], "msg": "must be an object, true or false"})
        return None
    f = {**DEFAULT_FILTER, **value}
    if f["type"] != "butterworth":
        errors.append({"loc": ["filter", "type"], "msg": "only 'butterworth' is supported"})
    if not _number(f["cutoff_hz"]) or not 0 < f["cutoff_hz"] < fps / 2:
        errors.append(
            {
                "loc": ["filter", "cutoff_hz"],
                "msg": f"must be a number in (0, {fps / 2:g}) (below half the frame rate)",
            }
        )
    if not _number(f["order"]) or f["order"] != int(f["order"]) or f["order"] < 2 or f["order"] % 2:
        errors.append({"loc": ["filter", "order"], "msg": "must be an even integer >= 2"})
    unknown = sorted(set(f) - set(DEFAULT_FILTER))
    for k in unknown:
        errors.append({"loc": ["filter", k], "msg": "unknown field"})
    return {
        "type": "butterworth",
        "cutoff_hz": float(f["cutoff_hz"]) if _number(f["cutoff_hz"]) else 0,
        "order": int(f["order"]) if _number(f["order"]) else 0,
    }


def validate_take(body: Any, store: Any, tenant: str | None = None) -> dict:
    """The columns of a new take from a ``POST /v1/takes`` body, or a 422 ProblemError."""
    from hullskel.worker.hull.camera import RigError, parse_rig
    from hullskel.worker.params import InputError, parse_params

    if not isinstance(body, dict):
        raise invalid([{"loc": ["body"], "msg": "must be a JSON object"}])
    errors: list[dict] = []
    known = {"rig_id", "rig", "params", "fps", "filter", "hold_segment_lengths"}
    errors += [{"loc": [k], "msg": "unknown field"} for k in sorted(set(body) - known)]
    rig_id, rig = body.get("rig_id"), body.get("rig")
    if (rig_id is None) == (rig is None):
        errors.append({"loc": ["rig"], "msg": "give rig or rig_id (one of them)"})
    elif rig_id is not None:
        stored = store.get_rig(rig_id, tenant) if isinstance(rig_id, str) else None
        if stored is None:
            errors.append({"loc": ["rig_id"], "msg": f"no rig with id {rig_id!r}"})
        else:
            rig = {k: v for k, v in stored.items() if k not in ("id", "created_at")}
    if isinstance(rig, dict):
        try:
            parse_rig(rig)
        except RigError as exc:
            errors += [{"loc": ["rig", *e["loc"]], "msg": e["msg"]} for e in exc.errors]
    elif rig is not None:
        errors.append({"loc": ["rig"], "msg": "must be a rig object"})
    params = body.get("params") or {}
    try:
        if parse_params(params).kind != "full":
            errors.append({"loc": ["params", "kind"], "msg": "a take's frames are full jobs"})
    except InputError as exc:
        errors.append({"loc": exc.loc, "msg": exc.detail})
    fps = body.get("fps", DEFAULT_FPS)
    if not _number(fps) or not 0 < fps <= 10000:
        errors.append({"loc": ["fps"], "msg": "must be a number in (0, 10000]"})
        fps = DEFAULT_FPS
    filt = parse_filter(body.get("filter"), float(fps), errors)
    hold = body.get("hold_segment_lengths", DEFAULT_HOLD)
    if not _number(hold) or hold != int(hold) or not 0 <= hold <= 100:
        errors.append({"loc": ["hold_segment_lengths"], "msg": "must be an integer in 0..100"})
    if errors:
        raise invalid(errors)
    return {
        "rig_id": rig_id,
        "rig": rig,
        "params": params,
        "fps": float(fps),
        "filter": filt,
        "hold_after": int(hold),
    }


def frame_slot(
    take: dict, index: Any, timestamp: Any, next_slot: int
) -> tuple[int, int | None, float | None]:
    """(slot, index, timestamp) of a new frame; 422 when index/timestamp are not numbers."""
    errors = []
    if index is not None:
        try:
            index = (
                int(index)
                if not isinstance(index, bool) and float(index) == int(float(index))
                else None
            )
        except (TypeError, ValueError):
            index = None
        if index is None or not 0 <= index <= MAX_SLOT:
            errors.append({"loc": ["index"], "msg": f"must be an integer in 0..{MAX_SLOT}"})
    if timestamp is not None:
        try:
            timestamp = float(timestamp)
        except (TypeError, ValueError):
            timestamp = math.nan
        if not math.isfinite(timestamp) or not 0 <= timestamp * take["fps"] <= MAX_SLOT:
            errors.append({"loc": ["timestamp"], "msg": "must be a finite number of seconds >= 0"})
    if errors:
        raise invalid(errors)
    if index is not None:
        return index, index, timestamp
    if timestamp is not None:
        return int(round(timestamp * take["fps"])), None, timestamp
    return next_slot, None, None


def frame_params(take: dict, given: Any, previous: dict | None = None) -> tuple[dict, bool]:
    """The job params of a frame: the take's, overridden by the frame's, plus held lengths
    and, with ``previous`` (the joints of the frame before it, see :func:`previous_joints`)
    and the fit on, ``fit_start``: the body fit tries that pose too (FIT.md "Takes")."""
    params = copy.deepcopy(take["params"])
    if isinstance(given, dict):
        for k, v in given.items():
            if k == "subject" and isinstance(v, dict) and isinstance(params.get("subject"), dict):
                params["subject"] = {**params["subject"], **v}
            else:
                params[k] = v
    elif given is not None:
        raise invalid([{"loc": ["params"], "msg": "must be a JSON object"}])
    params.setdefault("preview", False)  # a take's frames draw no pictures unless asked
    held = False
    subject = params.get("subject") if isinstance(params.get("subject"), dict) else {}
    if take["segment_lengths"] and not subject.get("segment_lengths"):
        params["subject"] = {**subject, "segment_lengths": dict(take["segment_lengths"])}
        held = True
    if previous and params.get("fit", True) is not False and "fit_start" not in params:
        params["fit_start"] = {n: list(v) for n, v in previous.items()}
    return params, held


#: How far back a frame's fit may take its extra start from (at least the slot just before):
#: on the dev split's hard takes at 60 fps (``bench/take_accuracy.py``), a start from 2 or 4
#: frames back gave 36.4 / 35.5 mm, from the frame just before 37.2, and none 49.4.
START_MAX_AGE_S = 0.07


def previous_joints(
    takes: TakeStore, store: Any, take: dict, slot: int, just_done: Any = None
) -> dict | None:
    """The joints of the nearest earlier frame within :data:`START_MAX_AGE_S` (the slot just
    before at least) that has succeeded with all 15, else None.

    Frames sent faster than they are done may find the frame before still running and take
    one further back; a frame also gets its start again when it is dispatched, from the
    frames done by then (:func:`dispatch_params`). ``just_done(job_id)`` gives a result the
    job manager has but may not have stored yet (JSON text or dict), None otherwise.
    """
    from hullskel.worker.io.export import JOINT_NAMES

    if slot <= 0:
        return None
    back = max(1, int(round(START_MAX_AGE_S * float(take["fps"]))))
    for fr in takes.frames_between(take["id"], slot - back, slot - 1):  # nearest first
        result = just_done(fr["job_id"]) if just_done is not None else None
        if result is not None:
            result = _loads(result) if isinstance(result, (str, bytes)) else result
            joints = result.get("joints") if isinstance(result, dict) else None
        else:
            job = store.get_job(fr["job_id"])
            if job is None or job["status"] != "succeeded":
                continue
            joints = _loads(fr["joints"]) if fr["joints"] else _result_of(store, fr["job_id"])[0]
        if isinstance(joints, dict) and all(_xyz(joints.get(n)) for n in JOINT_NAMES):
            return {n: [float(v) for v in joints[n]] for n in JOINT_NAMES}
    return None


def dispatch_params(
    takes: TakeStore, store: Any, job_id: str, params: dict, just_done: Any = None
) -> dict:
    """A job's params as it goes to a worker: a take's frame sent without ``fit_start`` (its
    previous frames were not done when it came: a rig that streams frames faster than the
    workers finish them) gets one from the frames done by now (:func:`previous_joints`).
    The stored params stay as submitted (a replay hashes the same); the result's
    ``fit.hypothesis`` says when that start won.  Called by the job manager's dispatcher."""
    if params.get("fit", True) is False or "fit_start" in params:
        return params
    frame = takes.take_of_job(job_id)
    if frame is None:
        return params
    previous = previous_joints(takes, store, frame, frame["slot"], just_done)
    if previous is None:
        return params
    return {**params, "fit_start": previous}


def _xyz(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) == 3 and all(_number(x) for x in v)


def frame_job_params(
    takes: TakeStore, store: Any, take: dict, slot: int, given: Any
) -> tuple[dict, bool]:
    """:func:`frame_params` for a frame about to go into ``slot``, with its previous frame's
    joints as the fit's extra start.

    A replay (the slot already holds a frame: the same ``Idempotency-Key`` sent again) gets
    what the take added to the first attempt's params (held lengths, ``fit_start``), not what
    it would add now, so that the request hashes match whenever the bodies do.
    """
    existing = takes.frame_at(take["id"], slot)
    if existing is None:
        return frame_params(take, given, previous_joints(takes, store, take, slot))
    params, _ = frame_params({**take, "segment_lengths": None}, given)
    first = takes.job_params(existing["job_id"])
    if "fit_start" in first and "fit_start" not in params:
        params["fit_start"] = first["fit_start"]
    held = bool(existing["held_lengths"])
    lengths = (first.get("subject") or {}).get("segment_lengths")
    if held and lengths and not (params.get("subject") or {}).get("segment_lengths"):
        params["subject"] = {**(params.get("subject") or {}), "segment_lengths": lengths}
    return params, held


# --------------------------------------------------------------------------- views


def _result_of(store: Any, job_id: str) -> tuple[dict | None, dict]:
    """(joints, fit summary) of a succeeded job's result: the summary keeps the fit's
    ``energy`` and ``lengths`` (what the take judges frames and holds lengths by)."""
    text = store.result_text(job_id)
    if not text:
        return None, {}
    result = json.loads(text)
    joints = result.get("joints") or {}
    fit = result.get("fit") if isinstance(result.get("fit"), dict) else {}
    summary = {k: fit[k] for k in ("energy", "lengths") if k in fit}
    return (joints if isinstance(joints, dict) else None), summary


def _loads(text: str) -> Any:
    """JSON of cached joints: orjson (5x the json module: most of a long take's read), json for
    what orjson refuses (a NaN written by an older version)."""
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


class _Frame(dict):
    """A frame's state whose ``joints`` and ``fit`` (summary) are parsed from their cached JSON
    on first use: a take's view and its event stream never look at them, and parsing 15
    joints a frame was most of a long take's read (``bench/takes.py``)."""

    def __missing__(self, key: str) -> Any:
        if key not in ("joints", "fit"):
            raise KeyError(key)
        text = self.get(f"{key}_json")
        value = _loads(text) if text else None
        if key == "fit" and not isinstance(value, dict):
            value = {}
        self[key] = value
        return value


def frame_states(takes: TakeStore, store: Any, take: dict) -> list[dict]:
    """Each frame with its job's status; succeeded frames' joints and fit summary are cached
    on first sight (``fr["joints"]``, ``fr["fit"]``, parsed when first asked for)."""
    out = []
    frames = takes.frames(take["id"])
    jobs = store.get_jobs([fr["job_id"] for fr in frames])  # one read, not one per frame
    for fr in frames:
        job = jobs.get(fr["job_id"]) or {
            "status": "failed",
            "stage": "done",
            "progress": 0.0,
            "error": {"detail": "job not found"},
        }
        state = _Frame(
            fr,
            joints_json=fr.pop("joints"),
            fit_json=fr.pop("fit"),
            status=job["status"],
            stage=job["stage"],
            progress=job["progress"],
            error=job.get("error"),
        )
        # the fit summary is NULL for frames cached before it was kept: read those once too
        if job["status"] == "succeeded" and not (state["joints_json"] and state["fit_json"]):
            joints, fit = _result_of(store, fr["job_id"])
            state["joints"], state["fit"] = joints or {}, fit
            takes.set_joints(take["id"], fr["slot"], state["joints"], fit)
        out.append(state)
    return out


def refresh_lengths(takes: TakeStore, take: dict, frames: list[dict]) -> dict:
    """Hold the segment lengths once the first ``hold_after`` trusted frames are in.

    Trusted: succeeded, and a fit energy not far above the other candidates'
    (``tracks.ENERGY_RATIO``); a frame the fit got wrong is skipped rather than let into
    the lengths every later frame is held to.  After ``HOLD_SEARCH * hold_after``
    succeeded frames the lengths are held from what there is.
    """
    if take["segment_lengths"] or take["hold_after"] <= 0:
        return take
    subject = take["params"].get("subject") or {}
    if isinstance(subject, dict) and subject.get("segment_lengths"):
        return take  # the client gave them: nothing to estimate
    from hullskel.worker.io.export import joint_array
    from hullskel.worker.takes.tracks import held_lengths

    need = take["hold_after"]
    good: list[dict] = []
    for fr in frames:
        if fr["status"] in ("queued", "running"):
            return take  # an earlier frame may still succeed: wait for it
        if fr["status"] == "succeeded" and fr["joints"]:
            good.append(fr)
        if len(good) >= need:
            try:
                lengths, used = held_lengths(
                    joint_array([g["joints"] for g in good]),
                    [g["fit"].get("lengths") for g in good],
                    np.array([_energy(g) for g in good]),
                )
            except ValueError:
                return take
            if used.sum() >= need or len(good) >= HOLD_SEARCH * need:
                break
    else:
        return take
    slots = [g["slot"] for g, u in zip(good, used, strict=True) if u]
    if lengths and takes.hold_lengths(take["id"], lengths, slots):
        take = {**take, "segment_lengths": lengths, "segment_lengths_from": slots}
    return take


def _energy(fr: dict) -> float:
    e = fr["fit"].get("energy") if isinstance(fr["fit"], dict) else None
    return float(e) if _number(e) else math.nan


def _time(take: dict, fr: dict) -> float:
    return fr["timestamp"] if fr["timestamp"] is not None else fr["slot"] / take["fps"]


def take_summary(take: dict, frames: list[dict]) -> dict:
    """Frame count, status counts, done, and the segment-length status (what the take's event
    stream compares between polls, without building every frame's view)."""
    counts = dict.fromkeys(("queued", "running", "succeeded", "failed", "cancelled"), 0)
    for fr in frames:
        counts[fr["status"]] = counts.get(fr["status"], 0) + 1
    subject = take["params"].get("subject") or {}
    if isinstance(subject, dict) and subject.get("segment_lengths"):
        status = "given"
    elif take["segment_lengths"]:
        status = "held"
    else:
        status = "estimating" if take["hold_after"] > 0 else "off"
    return {
        "id": take["id"],
        "frame_count": len(frames),
        "counts": counts,
        "done": all(fr["status"] in TERMINAL for fr in frames),
        "segment_lengths": status,
    }


def take_view(take: dict, frames: list[dict]) -> dict:
    tid = take["id"]
    summary = take_summary(take, frames)
    counts, status = summary["counts"], summary["segment_lengths"]
    return {
        "id": tid,
        "rig_id": take["rig_id"],
        "params": take["params"],
        "fps": take["fps"],
        "filter": take["filter"],
        "left_right": "consistent across frames",
        "segment_lengths": {
            "status": status,
            "hold_after": take["hold_after"],
            "values": take["segment_lengths"],
            "from_frames": take["segment_lengths_from"],
            "note": "median lengths of the first trusted frames (succeeded, fit energy not far "
            "above the others'), passed to later frames' jobs as params.subject.segment_lengths",
        },
        "created_at": take["created_at"],
        "frame_count": summary["frame_count"],
        "counts": counts,
        "done": summary["done"],
        "frames": [
            {
                "slot": fr["slot"],
                "index": fr["frame_index"],
                "timestamp": fr["timestamp"],
                "time": _time(take, fr),
                "job_id": fr["job_id"],
                "status": fr["status"],
                "stage": fr["stage"],
                "progress": fr["progress"],
                "segment_lengths_held": bool(fr["held_lengths"]),
                "links": {"job": f"/v1/jobs/{fr['job_id']}"},
            }
            for fr in frames
        ],
        "links": {
            "self": f"/v1/takes/{tid}",
            "frames": f"/v1/takes/{tid}/frames",
            "tracks": f"/v1/takes/{tid}/tracks",
            "export": f"/v1/takes/{tid}/export",
            "viewer": f"/viewer?take={tid}",
        },
    }


def track_array(take: dict, frames: list[dict], consistent: bool = True, filtered: bool = True):
    """(TakeTracks over slots first..last, first slot): ``tracks.take_tracks`` of the frames'
    joints with their fit energies.  ``filtered`` bridges flagged frames and runs the take's
    filter (when it has one); without it every frame keeps its own joints (relabelled with
    ``consistent``), flagged or not."""
    from hullskel.worker.io.export import joint_array
    from hullskel.worker.takes.tracks import TakeTracks, take_tracks

    if not frames:
        empty = np.zeros(0, bool)
        return (
            TakeTracks(np.full((0, 15, 3), np.nan), np.zeros((0, 2), bool), empty, empty, empty),
            0,
        )
    first = frames[0]["slot"]
    n = frames[-1]["slot"] - first + 1
    items: list[Any] = [None] * n
    energies = np.full(n, np.nan)
    for fr in frames:
        if fr["status"] == "succeeded" and fr["joints"]:
            items[fr["slot"] - first] = fr["joints"]
            energies[fr["slot"] - first] = _energy(fr)
    tracks = take_tracks(
        joint_array(items),
        take["fps"],
        energies,
        filter=take["filter"] if filtered else None,
        consistent=consistent,
        smooth=filtered,
    )
    return tracks, first


def tracks_view(take: dict, frames: list[dict], consistent: bool, filtered: bool) -> dict:
    from hullskel.worker.io.export import BONES, JOINT_NAMES

    tracks, first = track_array(take, frames, consistent, filtered)
    P, swaps = tracks.joints, tracks.swaps
    by_slot = {fr["slot"]: fr for fr in frames}
    rig = take["rig"]
    out_frames = []
    for i in range(len(P)):
        fr = by_slot.get(first + i)
        ok = np.all(np.isfinite(P[i]), axis=1)
        out_frames.append(
            {
                "slot": first + i,
                "time": _time(take, fr) if fr else (first + i) / take["fps"],
                "job_id": fr["job_id"] if fr else None,
                "status": fr["status"] if fr else "missing",
                "swapped": {"legs": bool(swaps[i, 0]), "arms": bool(swaps[i, 1])},
                "flagged": str(tracks.why[i]) or None,
                "bridged": bool(tracks.bridged[i]),
                "joints": (
                    {n: P[i, j].tolist() for j, n in enumerate(JOINT_NAMES) if ok[j]}
                    if ok.any()
                    else None
                ),
            }
        )
    return {
        "take_id": take["id"],
        "fps": take["fps"],
        "units": rig.get("units", "mm"),
        "up": rig.get("up", [0, 0, 1]),
        "joint_names": list(JOINT_NAMES),
        "bones": [list(b) for b in BONES],
        "left_right": "consistent" if consistent else "as computed",
        "filter": take["filter"] if filtered else None,
        "frames": out_frames,
    }


EXPORT_MEDIA = {
    "bvh": "text/plain",
    "trc": "text/plain",
    "csv": "text/csv",
    "json": "application/json",
}


def export_text(
    take: dict, frames: list[dict], fmt: str, *, filtered: bool, out_units: str | None, y_up: bool
) -> str:
    from hullskel.worker.hull.camera import UNIT_MM
    from hullskel.worker.io.export import ExportError, export_tracks

    if out_units is not None and out_units not in UNIT_MM:
        raise invalid([{"loc": ["query", "out_units"], "msg": f"must be one of {sorted(UNIT_MM)}"}])
    P = track_array(take, frames, True, filtered)[0].joints
    if not np.isfinite(P).any():
        raise ProblemError(
            409, "Nothing to export", "no frame of this take has succeeded yet", slug="not-ready"
        )
    rig = take["rig"]
    kw: dict[str, Any] = {"units": rig.get("units", "mm")}
    if out_units:
        kw["out_units"] = out_units
    if fmt in ("bvh", "trc", "json"):
        kw["up"] = rig.get("up", [0, 0, 1])
    if fmt == "trc":
        kw["y_up"] = y_up
        kw["filename"] = f"{take['id']}.trc"
    try:
        return export_tracks(P, take["fps"], fmt, **kw)
    except ExportError as exc:
        raise ProblemError(409, "Nothing to export", str(exc), slug="not-ready") from None
