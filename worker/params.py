"""A job's params, checked: resolution, force order, subject priors, facing hint, fit.

Also the two errors every stage raises: :class:`PipelineError` (the step that
could not proceed) and :class:`InputError` (the input is at fault, with a JSON
location).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SEGMENT_LENGTH_NAMES = (
    "torso_neck", "neck_head", "torso_hip", "hip_knee", "knee_ankle",
    "neck_shoulder", "shoulder_elbow", "elbow_wrist",
)  # fmt: skip
RESOLUTION_RANGE = (16, 384)  # above 384 the field alone needs several GB and seconds
FORCE_ORDER_RANGE = (1, 8)


class PipelineError(Exception):
    """A frame that could not be processed: ``step`` says where, ``detail`` why."""

    def __init__(self, step: str, detail: str, loc: list | None = None):
        self.step = step
        self.detail = detail
        self.loc = loc or []
        super().__init__(f"{step}: {detail}")


class InputError(PipelineError):
    """The input itself is invalid (the service answers 422 before queueing)."""

    def __init__(self, loc: list, msg: str):
        super().__init__("input", msg, loc)


# --------------------------------------------------------------------------- params


@dataclass
class Params:
    """Validated job parameters (API.md ``params``); lengths in rig units."""

    kind: str = "full"
    resolution: int = 128
    force_order: int = 3
    height: float | None = None
    segment_lengths: dict[str, float] | None = None
    facing_hint: np.ndarray | None = None
    fill_holes: int | None = (
        None  # px; None: hullskel.worker.hull.carve.HOLE_FRACTION of the image, 0: off
    )
    fit: bool = True  # the body fit after the rigid stage (hullskel.worker.rigid.fit)
    # one more start pose for the body fit (joint name -> world position, rig units), e.g.
    # a take's previous frame (hullskel.service.takes.frame_params)
    fit_start: dict[str, np.ndarray] | None = None
    # 2-D keypoints for the body fit: camera -> joint name -> [x, y, confidence] (full-res
    # px; hullskel.worker.rigid.fit.keypoints), e.g. a video take's BlazePose landmarks
    keypoints: dict[str, dict[str, list[float]]] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "kind": self.kind,
            "resolution": self.resolution,
            "force_order": self.force_order,
        }
        subject: dict[str, Any] = {}
        if self.height is not None:
            subject["height"] = self.height
        if self.segment_lengths:
            subject["segment_lengths"] = dict(self.segment_lengths)
        if subject:
            out["subject"] = subject
        if self.facing_hint is not None:
            out["facing_hint"] = self.facing_hint.tolist()
        if self.fill_holes is not None:
            out["fill_holes"] = self.fill_holes
        if not self.fit:
            out["fit"] = False
        if self.fit_start is not None:
            out["fit_start"] = {n: v.tolist() for n, v in self.fit_start.items()}
        if self.keypoints is not None:
            out["keypoints"] = {c: dict(j) for c, j in self.keypoints.items()}
        return out


def _finite_positive(value: Any, loc: list) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(loc, "must be a number")
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise InputError(loc, f"must be a finite positive number, got {value!r}")
    return v


def _bounded_int(value: Any, lo: int, hi: int, loc: list) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value != int(value)
    ):
        raise InputError(loc, f"must be an integer in {lo}..{hi}")
    v = int(value)
    if not lo <= v <= hi:
        raise InputError(loc, f"must be in {lo}..{hi}, got {v}")
    return v


def _parse_fit_start(value: Any) -> dict[str, np.ndarray]:
    """``params.fit_start``: an object with the 15 joints (API.md ``joint_names``), 3 finite
    numbers each; as the Result's ``joints``, so a previous frame's can be passed on."""
    from hullskel.worker.joint_set import JOINT_NAMES

    loc = ["params", "fit_start"]
    if not isinstance(value, dict):
        raise InputError(loc, "must be a JSON object of the 15 joints")
    unknown = sorted(set(value) - set(JOINT_NAMES))
    if unknown:
        raise InputError([*loc, unknown[0]], f"unknown joint; expected {', '.join(JOINT_NAMES)}")
    missing = [n for n in JOINT_NAMES if n not in value]
    if missing:
        raise InputError(loc, f"needs all 15 joints; missing {', '.join(missing)}")
    out = {}
    for n in JOINT_NAMES:
        v = value[n]
        ok = isinstance(v, (list, tuple)) and len(v) == 3
        ok = ok and all(not isinstance(x, bool) and isinstance(x, (int, float)) for x in v)
        if not ok or not all(math.isfinite(x) for x in v):
            raise InputError([*loc, n], "must be 3 finite numbers")
        out[n] = np.asarray(v, dtype=np.float64)
    return out


def _parse_keypoints(value: Any, loc: list) -> dict[str, dict[str, list[float]]]:
    """``params.keypoints`` checked: a JSON object, camera name -> object of joint names
    (``JOINT_NAMES``) -> 3 finite numbers ``[x, y, confidence]``, confidence in 0..1.
    Raises :class:`InputError` naming the bad field (camera names are checked against the
    rig where the rig is known: :func:`keypoint_camera_errors`)."""
    from hullskel.worker.joint_set import JOINT_NAMES

    if not isinstance(value, dict):
        raise InputError(loc, "must be a JSON object: camera name -> {joint: [x, y, confidence]}")
    out = {}
    for cam, joints in value.items():
        if not isinstance(joints, dict):
            raise InputError([*loc, cam], "must be a JSON object: joint name -> [x, y, confidence]")
        got = {}
        for name, v in joints.items():
            if name not in JOINT_NAMES:
                raise InputError(
                    [*loc, cam, name], f"unknown joint; expected {', '.join(JOINT_NAMES)}"
                )
            ok = isinstance(v, (list, tuple)) and len(v) == 3
            ok = ok and all(not isinstance(x, bool) and isinstance(x, (int, float)) for x in v)
            if not ok or not all(math.isfinite(x) for x in v):
                raise InputError([*loc, cam, name], "must be 3 finite numbers [x, y, confidence]")
            if not 0.0 <= v[2] <= 1.0:
                raise InputError([*loc, cam, name], f"confidence must be in 0..1, got {v[2]!r}")
            got[name] = [float(x) for x in v]
        out[cam] = got
    return out


def keypoint_camera_errors(keypoints: Any, names: Any) -> list[dict]:
    """Errors (``{"loc", "msg"}``) for ``params.keypoints`` cameras not among ``names``
    (the rig's)."""
    if not isinstance(keypoints, dict):
        return []
    return [
        {"loc": ["params", "keypoints", c], "msg": f"no camera named {c!r} in the rig"}
        for c in sorted(set(keypoints) - set(names))
    ]


def parse_params(params: dict[str, Any] | None) -> Params:
    """Validate API.md params; raise :class:`InputError` naming the field."""
    params = params or {}
    if not isinstance(params, dict):
        raise InputError(["params"], "must be a JSON object")
    p = Params()
    p.kind = params.get("kind", "full")
    if p.kind not in ("full", "carve", "skeleton"):
        raise InputError(["params", "kind"], "must be one of full, carve, skeleton")
    if "resolution" in params:
        p.resolution = _bounded_int(
            params["resolution"], *RESOLUTION_RANGE, ["params", "resolution"]
        )
    if "force_order" in params:
        p.force_order = _bounded_int(
            params["force_order"], *FORCE_ORDER_RANGE, ["params", "force_order"]
        )
    subject = params.get("subject") or {}
    if not isinstance(subject, dict):
        raise InputError(["params", "subject"], "must be a JSON object")
    if subject.get("height") is not None:
        p.height = _finite_positive(subject["height"], ["params", "subject", "height"])
    lengths = subject.get("segment_lengths")
    if lengths is not None:
        if not isinstance(lengths, dict):
            raise InputError(["params", "subject", "segment_lengths"], "must be a JSON object")
        unknown = sorted(set(lengths) - set(SEGMENT_LENGTH_NAMES))
        if unknown:
            raise InputError(
                ["params", "subject", "segment_lengths", unknown[0]],
                f"unknown segment; expected {', '.join(SEGMENT_LENGTH_NAMES)}",
            )
        # 0 (as in API.md's example) means "not given": estimate that one from the subject.
        p.segment_lengths = {
            k: _finite_positive(v, ["params", "subject", "segment_lengths", k])
            for k, v in lengths.items()
            if v not in (0, None)
        } or None
    if params.get("fill_holes") is not None:
        p.fill_holes = _bounded_int(params["fill_holes"], 0, 10**8, ["params", "fill_holes"])
    if "fit" in params and params["fit"] is not None:
        if not isinstance(params["fit"], bool):
            raise InputError(["params", "fit"], "must be true or false")
        p.fit = params["fit"]
    if params.get("fit_start") is not None:
        p.fit_start = _parse_fit_start(params["fit_start"])
    if params.get("keypoints") is not None:
        p.keypoints = _parse_keypoints(params["keypoints"], ["params", "keypoints"])
    hint = params.get("facing_hint")
    if hint is not None:
        try:
            h = np.asarray(hint, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(["params", "facing_hint"], "must be 3 numbers") from None
        if h.shape != (3,) or not np.all(np.isfinite(h)) or np.linalg.norm(h) < 1e-9:
            raise InputError(["params", "facing_hint"], "must be 3 finite numbers, not all zero")
        p.facing_hint = h / np.linalg.norm(h)
    p.extra = {
        k: v
        for k, v in params.items()
        if k
        not in (
            "kind",
            "resolution",
            "force_order",
            "subject",
            "facing_hint",
            "fill_holes",
            "fit",
            "fit_start",
            "keypoints",
        )
    }
    return p
