"""A fake job function with all 15 joints, for takes, exports, events, previews and the viewer.

``params["take_fake"]``: ``t`` (s) poses a walking figure at that time (1 Hz gait, Z up,
facing +Y, so the subject's left is -X); ``swap_legs`` / ``swap_arms`` mislabel the frame;
``fail`` fails it; ``sleep`` (s) spreads progress over that time.  The result echoes the
``segment_lengths`` the job was given, and with ``want_preview`` carries a small PNG.
"""

from __future__ import annotations

import math
import time

import numpy as np

JOINTS = {  # mm, standing, Z up, facing +Y: the subject's left is -X
    "torso": (0, 0, 1050), "neck": (0, 0, 1450), "head": (0, 0, 1650),
    "left_hip": (-100, 0, 950), "left_knee": (-100, 0, 500), "left_ankle": (-100, 0, 80),
    "right_hip": (100, 0, 950), "right_knee": (100, 0, 500), "right_ankle": (100, 0, 80),
    "left_shoulder": (-200, 0, 1450), "left_elbow": (-230, 0, 1150),
    "left_wrist": (-250, 0, 900),
    "right_shoulder": (200, 0, 1450), "right_elbow": (230, 0, 1150),
    "right_wrist": (250, 0, 900),
}  # fmt: skip
BONES = [
    ["torso", "neck"],
    ["neck", "head"],
    ["torso", "left_hip"],
    ["left_hip", "left_knee"],
    ["left_knee", "left_ankle"],
    ["torso", "right_hip"],
    ["right_hip", "right_knee"],
    ["right_knee", "right_ankle"],
    ["neck", "left_shoulder"],
    ["left_shoulder", "left_elbow"],
    ["left_elbow", "left_wrist"],
    ["neck", "right_shoulder"],
    ["right_shoulder", "right_elbow"],
    ["right_elbow", "right_wrist"],
]
PREVIEW_BGR = (40, 200, 90)


def walking_joints(t: float) -> dict[str, list[float]]:
    """Joints at time ``t``: legs and arms swing +-Y at 1 Hz, opposite sides in anti-phase."""
    out = {k: np.array(v, float) for k, v in JOINTS.items()}
    s = math.sin(2 * math.pi * t)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        out[f"{side}_knee"][1] += 120 * sign * s
        out[f"{side}_ankle"][1] += 250 * sign * s
        out[f"{side}_elbow"][1] -= 80 * sign * s
        out[f"{side}_wrist"][1] -= 160 * sign * s
    out["torso"][1] = out["neck"][1] = out["head"][1] = 0.0
    return {k: v.tolist() for k, v in out.items()}


def swapped(joints: dict, part: str) -> dict:
    names = ("hip", "knee", "ankle") if part == "legs" else ("shoulder", "elbow", "wrist")
    out = dict(joints)
    for n in names:
        out[f"left_{n}"], out[f"right_{n}"] = joints[f"right_{n}"], joints[f"left_{n}"]
    return out


def take_job(payload: dict, progress=None) -> dict:
    params = payload.get("params") or {}
    spec = params.get("take_fake") or {}
    progress = progress or (lambda stage, fraction: None)
    stages = ("carving", "field", "skeleton", "rigid")
    sleep = float(spec.get("sleep", 0.0))
    for i, stage in enumerate(stages):
        progress(stage, (i + 0.5) / len(stages))
        if sleep:
            time.sleep(sleep / len(stages))
    if spec.get("fail"):
        from hullskel.worker.params import PipelineError

        raise PipelineError("carving", "the silhouettes do not intersect: no body (fake)")
    joints = walking_joints(float(spec.get("t", 0.0)))
    if spec.get("swap_legs"):
        joints = swapped(joints, "legs")
    if spec.get("swap_arms"):
        joints = swapped(joints, "arms")
    progress("done", 1.0)
    result = {
        "joint_names": list(JOINTS),
        "joints": joints,
        "bones": BONES,
        "curve_skeleton": [[joints["head"], joints["torso"], joints["left_ankle"]]],
        "timings_ms": {"total": 1000.0 * sleep},
        "warnings": [],
        "received_segment_lengths": (params.get("subject") or {}).get("segment_lengths"),
        "received_fit_start": params.get("fit_start"),
    }
    if payload.get("want_preview"):
        import cv2

        img = np.zeros((24, 32, 3), np.uint8)
        img[:] = PREVIEW_BGR
        result["preview_png"] = cv2.imencode(".png", img)[1].tobytes()
    return result
