"""The 15 joints of API.md and the 14 bones between them, parent first (one definition)."""

from __future__ import annotations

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
