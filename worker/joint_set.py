"""The 15 joints of API.md, the 14 bones between them (parent first) and the eight named
segments of ``params.subject.segment_lengths`` (one definition each)."""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "torso", "neck", "head",
    "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle",
    "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)  # fmt: skip
BONES: tuple[tuple[str, str], ...] = (
    ("torso", "neck"), ("neck", "head"),
    ("torso", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
    ("torso", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"),
    ("neck", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
    ("neck", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"),
)  # fmt: skip
#: ``params.subject.segment_lengths`` name -> the joint pairs it is measured on (both sides
#: averaged where there are two)
SEGMENTS: dict[str, tuple[tuple[str, str], ...]] = {
    "torso_neck": (("torso", "neck"),),
    "neck_head": (("neck", "head"),),
    "torso_hip": (("torso", "left_hip"), ("torso", "right_hip")),
    "hip_knee": (("left_hip", "left_knee"), ("right_hip", "right_knee")),
    "knee_ankle": (("left_knee", "left_ankle"), ("right_knee", "right_ankle")),
    "neck_shoulder": (("neck", "left_shoulder"), ("neck", "right_shoulder")),
    "shoulder_elbow": (("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow")),
    "elbow_wrist": (("left_elbow", "left_wrist"), ("right_elbow", "right_wrist")),
}


def segment_lengths_of(joints) -> dict[str, float]:
    """The eight segment lengths (:data:`SEGMENTS`) measured on one skeleton, left and
    right averaged; ``joints``: name -> (3,) position, any units (the lengths are in them)."""

    def d(a: str, b: str) -> float:
        return float(np.linalg.norm(np.asarray(joints[a], float) - np.asarray(joints[b], float)))

    return {name: sum(d(a, b) for a, b in pairs) / len(pairs) for name, pairs in SEGMENTS.items()}
