"""Synthetic captures: posed human bodies, camera rings, exact silhouettes, realistic noise.

Used by tests, benchmarks and ``make demo``; never by the service at run time.

A body is a union of convex primitives around a 15-joint skeleton (the joint names and
definitions of API.md): *round cones* (two spheres and the cone tangent to both: torso
links, limbs, hands, feet) and *ellipsoids* (pelvis, abdomen, chest, head, forefoot).
A pose (:class:`Pose`) is a set of unit bone directions and body-part frames, free of
lengths, so any pose -- parametric, DeepMimic or CMU BVH -- can be put on any subject
(:class:`Subject`: stature, build, proportions): the skeleton is rebuilt with the
subject's own segment lengths (retargeting), then fleshed out (:func:`body_from_joints`).

World frame: the rig frame of API.md, millimetres, +Z up, the floor is z = 0. A
parametric pose faces +Y (``yaw_deg`` turns it); "left" is the subject's own left,
``left = up x forward``.

Ground truth (``Body.joints``) follows API.md: torso = on the spine 6 % of stature above
the hip-joint midpoint (along the pelvis axis); neck = base of the neck on the spine,
level with the shoulder joints; head = centre of the head; the others are joint centres.

Mocap (retargeted: bone directions and part frames are kept, lengths are the subject's):

- DeepMimic humanoid3d (metres, Y up, x forward, z right): its root is the pelvis at the
  hip-joint midpoint; our torso lies on the root's y axis (the pelvis -> chest line,
  where DeepMimic attaches its chest joint). DeepMimic's "neck" joint is the head body's
  joint, ~2 cm below the shoulders; our neck is instead on the chest's y axis level with
  the shoulder joints (where DeepMimic attaches them), and our head = neck + head length
  along the head body's y axis (the head sphere's centre sits on it). Hands follow the
  forearm (the wrist is fixed), feet the ankle frame's x axis (DeepMimic's foot box).
- CMU BVH (cgspeed 31-joint files; CMU units x 0.056444 -> m, Y up, z forward, x left):
  hips = LeftHip / RightHip, knees, ankles, shoulders = LeftShoulder / RightShoulder
  (glenohumeral), elbows, wrists map directly; the pelvis axis runs hip midpoint ->
  Chest2, the neck is the point of the lowerneck -> Neck axis level with the shoulder
  joints, the head axis is the Head joint's end-site direction, toes give the foot.
- Heights: the clip's root height above its standing ankle height (5th percentile of
  the lower ankle), scaled by leg length, is put above the subject's ankle height.

Regenerate the bundled sample capture with ``python -m worker.synthetic sample
worker/data/sample`` (deterministic).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numba import njit

from worker.camera import Camera, Rig, parse_rig, project_points_kernel
from worker.joint_set import BONES, JOINT_NAMES  # re-exported: the public vocabulary

PARAMETRIC_POSES: tuple[str, ...] = (
    "stand", "walk", "a_pose", "t_pose", "arms_up", "kick", "stoop", "crouch",
)  # fmt: skip
SIDES = ("left", "right")
UP = np.array([0.0, 0.0, 1.0])

_PACKAGE_DATA = Path(__file__).resolve().parent / "data"
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _unit(v: Any) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise ValueError("zero-length direction")
    return v / n


def _orth(v: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``v`` made perpendicular to unit ``ref`` and normalised (Gram-Schmidt)."""
    return _unit(v - np.dot(v, ref) * ref)


def _rot_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rodrigues(rvec: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]


# =========================================================================== subject


# Segment lengths as fractions of stature (Drillis & Contini / Winter's anthropometry).
DEFAULT_PROPORTIONS: dict[str, float] = {
    "ankle_height": 0.039,  # floor -> ankle joint centre
    "shank": 0.246,  # knee -> ankle
    "thigh": 0.240,  # hip -> knee (hip joint centre at ~0.525 H)
    "hip_half": 0.052,  # hip joint centre -> midline
    "chest_base": 0.150,  # hip midpoint -> lower thoracic spine point (internal)
    "neck": 0.293,  # hip midpoint -> neck (spine length; shoulders at ~0.818 H)
    "head": 0.117,  # neck -> head centre (~0.935 H, eye level)
    "head_semi": 0.064,  # head centre -> top of head
    "shoulder_half": 0.100,  # neck -> glenohumeral centre
    "upper_arm": 0.186,
    "forearm": 0.146,
    "hand": 0.108,  # wrist -> fingertip
    "foot": 0.152,  # heel -> toe tip
}
TORSO_FRACTION = 0.06  # API.md: torso point 6 % of stature above the hip midpoint


@dataclass(frozen=True)
class Subject:
    """A person's size: ``height`` (stature, mm), ``build`` (girth scale: 0.85 slim,
    1.0 average, 1.3 heavy) and ``proportions`` (fractions of stature, see
    ``DEFAULT_PROPORTIONS``; missing keys take the defaults)."""

    height: float = 1750.0
    build: float = 1.0
    proportions: dict[str, float] = field(default_factory=dict)

    def p(self, key: str) -> float:
        """Length of ``key`` in mm."""
        return self.height * self.proportions.get(key, DEFAULT_PROPORTIONS[key])

    @classmethod
    def random(cls, rng: np.random.Generator | int | None = None) -> Subject:
        """A plausible adult: stature 1.50-1.95 m, build 0.85-1.3, proportions +-2.5 %,
        rescaled so that the standing stature is exactly ``height``."""
        rng = _rng(rng)
        height = float(rng.uniform(1500.0, 1950.0))
        build = float(rng.uniform(0.85, 1.3))
        props = {
            k: v * float(np.clip(rng.normal(1.0, 0.025), 0.93, 1.07))
            for k, v in DEFAULT_PROPORTIONS.items()
        }
        stature_keys = ("ankle_height", "shank", "thigh", "neck", "head", "head_semi")
        stature = sum(props[k] for k in stature_keys)
        props = {k: (v / stature if k in stature_keys else v) for k, v in props.items()}
        props["chest_base"] = min(props["chest_base"], 0.8 * props["neck"])
        return cls(height, build, props)

    def segment_lengths(self) -> dict[str, float]:
        """Distances between joints (mm), keyed as API.md's ``subject.segment_lengths``."""
        t = TORSO_FRACTION * self.height
        return {
            "torso_neck": self.p("neck") - t,
            "neck_head": self.p("head"),
            "torso_hip": math.hypot(t, self.p("hip_half")),
            "hip_knee": self.p("thigh"),
            "knee_ankle": self.p("shank"),
            "neck_shoulder": self.p("shoulder_half"),
            "shoulder_elbow": self.p("upper_arm"),
            "elbow_wrist": self.p("forearm"),
        }

    def to_dict(self) -> dict[str, Any]:
        return {"height": self.height, "build": self.build, "proportions": dict(self.proportions)}


# =========================================================================== poses


_POSE_KEYS = (
    "pelvis_up", "pelvis_left", "chest_up", "chest_left", "head_up", "head_fwd",
)  # fmt: skip
_SIDE_KEYS = ("thigh", "shank", "upper_arm", "forearm", "hand", "foot_fwd", "foot_up")


@dataclass(frozen=True, eq=False)
class Pose:
    """A pose free of lengths: unit directions in the world frame (Z up).

    ``vectors`` holds ``pelvis_up``, ``pelvis_left``, ``chest_up``, ``chest_left``,
    ``head_up``, ``head_fwd`` and per side (``left_``/``right_``) the bone directions
    ``thigh`` (hip->knee), ``shank``, ``upper_arm``, ``forearm``, ``hand`` (wrist ->
    fingertip) and the foot frame ``foot_fwd`` (heel->toe when flat), ``foot_up``.
    ``root`` is the hip midpoint divided by the clip's leg length, its z measured above
    the clip's standing ankle height; ``None`` puts the lowest point of the body on the
    floor (parametric poses).
    """

    name: str
    vectors: dict[str, np.ndarray]
    root: np.ndarray | None = None

    def rotated(self, yaw_deg: float) -> Pose:
        """The pose turned by ``yaw_deg`` about +Z (about the origin)."""
        R = _rot_z(yaw_deg)
        root = None if self.root is None else R @ self.root
        return Pose(self.name, {k: R @ v for k, v in self.vectors.items()}, root)

    def joints(self, subject: Subject | None = None) -> dict[str, np.ndarray]:
        """The 15 joints (mm) of this pose on ``subject`` (root at the origin if ``root`` is None)."""
        return _skeleton(self, subject or Subject())[0]


def _body_frame_pose(name: str, spec: dict[str, Any]) -> Pose:
    """A pose from directions in the body frame: (out, forward, up) per side, where
    "out" is the side's lateral direction; centreline keys in (left, forward, up)."""
    left, fwd = np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    basis_c = np.stack([left, fwd, UP])  # centreline: rows left, fwd, up
    vec: dict[str, np.ndarray] = {}
    for key in ("pelvis_up", "chest_up", "head_up", "head_fwd"):
        vec[key] = _unit(np.asarray(spec.get(key, (0, 1, 0) if key == "head_fwd" else (0, 0, 1))) @ basis_c)
    vec["pelvis_left"] = _orth(left, vec["pelvis_up"])
    vec["chest_left"] = _orth(left, vec["chest_up"])
    vec["head_fwd"] = _orth(vec["head_fwd"], vec["head_up"])
    for side, sign in (("left", 1.0), ("right", -1.0)):
        basis = np.stack([sign * left, fwd, UP])
        s = {**spec.get("both", {}), **spec.get(side, {})}
        for key in _SIDE_KEYS:
            default = {"foot_fwd": (0.12, 1, 0), "foot_up": (0, 0, 1), "hand": s.get("forearm", (0, 0, -1))}
            vec[f"{side}_{key}"] = _unit(np.asarray(s.get(key, default.get(key, (0, 0, -1)))) @ basis)
        vec[f"{side}_foot_up"] = _orth(vec[f"{side}_foot_up"], vec[f"{side}_foot_fwd"])
    return Pose(name, vec, None)


_ARMS_DOWN = {"upper_arm": (0.12, 0.0, -1), "forearm": (0.08, 0.18, -1), "hand": (0.05, 0.1, -1)}
_LEGS_STRAIGHT = {"thigh": (0.02, 0, -1), "shank": (0.0, 0, -1)}
_POSE_SPECS: dict[str, dict[str, Any]] = {
    "stand": {"both": {**_ARMS_DOWN, **_LEGS_STRAIGHT}},
    "walk": {
        "pelvis_up": (0, 0.05, 1), "chest_up": (0, 0.03, 1),
        "left": {"thigh": (0.02, -0.32, -1), "shank": (0, -0.62, -1), "foot_fwd": (0.1, 1, -0.5),
                 "upper_arm": (0.1, 0.3, -1), "forearm": (0.06, 0.75, -1)},
        "right": {"thigh": (0.02, 0.38, -1), "shank": (0.0, 0.08, -1), "foot_fwd": (0.1, 1, 0.15),
                  "upper_arm": (0.1, -0.3, -1), "forearm": (0.06, -0.05, -1)},
    },
    "a_pose": {"both": {"upper_arm": (1, 0, -1), "forearm": (1, 0.05, -0.9), "hand": (1, 0.05, -0.9),
                        "thigh": (0.16, 0, -1), "shank": (0.1, 0, -1)}},
    "t_pose": {"both": {"upper_arm": (1, 0, 0), "forearm": (1, 0, 0), "hand": (1, 0, 0),
                        "thigh": (0.1, 0, -1), "shank": (0.05, 0, -1)}},
    "arms_up": {"both": {"upper_arm": (0.35, 0.1, 1), "forearm": (0.2, 0.12, 1), "hand": (0.15, 0.1, 1),
                         **_LEGS_STRAIGHT}},
    "kick": {
        "pelvis_up": (0, -0.2, 1), "chest_up": (0, -0.05, 1), "head_up": (0, 0.1, 1),
        "both": {"upper_arm": (0.8, 0.3, -0.7), "forearm": (0.4, 0.8, -0.2), "hand": (0.3, 0.9, 0)},
        "left": {"thigh": (0.05, -0.1, -1), "shank": (0.0, -0.05, -1), "foot_fwd": (0.25, 1, 0)},
        "right": {"thigh": (0.05, 1.3, -0.55), "shank": (0.0, 1, -0.25), "foot_fwd": (0, 0.35, 1),
                  "foot_up": (0, -1, 0.35)},
    },
    "stoop": {
        "pelvis_up": (0, 0.9, 1), "chest_up": (0, 1.6, 1), "head_up": (0, 1.4, 1), "head_fwd": (0, 0.5, -1),
        "both": {"upper_arm": (0.1, 0.3, -1), "forearm": (0.05, 0.35, -1), "hand": (0.05, 0.3, -1),
                 "thigh": (0.03, 0.12, -1), "shank": (0.0, 0.02, -1)},
    },
    "crouch": {
        "pelvis_up": (0, 0.6, 1), "chest_up": (0, 0.75, 1), "head_up": (0, 0.15, 1),
        "both": {"upper_arm": (0.15, 1, -0.35), "forearm": (0.05, 1, 0.05), "hand": (0.0, 1, 0.0),
                 "thigh": (0.3, 1, -0.3), "shank": (0.08, -0.55, -1), "foot_fwd": (0.2, 1, 0)},
    },
}  # fmt: skip


def parametric_pose(name: str) -> Pose:
    """One of ``PARAMETRIC_POSES`` (facing +Y, feet on the floor)."""
    if name not in _POSE_SPECS:
        raise KeyError(f"unknown parametric pose {name!r}; have {sorted(_POSE_SPECS)}")
    return _body_frame_pose(name, _POSE_SPECS[name])


def _skeleton(pose: Pose, subject: Subject) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Joints (15, mm) and body-part frames ("hints") of ``pose`` on ``subject``."""
    v = pose.vectors
    H = subject.height
    leg = subject.p("thigh") + subject.p("shank")
    if pose.root is None:
        hip_mid = np.zeros(3)
    else:
        hip_mid = pose.root * leg + np.array([0.0, 0.0, subject.p("ankle_height")])
    pu = v["pelvis_up"]
    pl = _orth(v["pelvis_left"], pu)
    cu = v["chest_up"]
    cl = _orth(v["chest_left"], cu)
    torso = hip_mid + TORSO_FRACTION * H * pu
    chest_base = hip_mid + subject.p("chest_base") * pu
    neck = chest_base + (subject.p("neck") - subject.p("chest_base")) * cu
    head = neck + subject.p("head") * v["head_up"]
    j: dict[str, np.ndarray] = {"torso": torso, "neck": neck, "head": head}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        hip = hip_mid + sign * subject.p("hip_half") * pl
        knee = hip + subject.p("thigh") * v[f"{side}_thigh"]
        ankle = knee + subject.p("shank") * v[f"{side}_shank"]
        shoulder = neck + sign * subject.p("shoulder_half") * cl
        elbow = shoulder + subject.p("upper_arm") * v[f"{side}_upper_arm"]
        wrist = elbow + subject.p("forearm") * v[f"{side}_forearm"]
        j.update({f"{side}_hip": hip, f"{side}_knee": knee, f"{side}_ankle": ankle,
                  f"{side}_shoulder": shoulder, f"{side}_elbow": elbow, f"{side}_wrist": wrist})  # fmt: skip
    hints = {k: v[k] for k in v}
    hints.update({"pelvis_left": pl, "chest_left": cl, "chest_base": chest_base, "hip_mid": hip_mid})
    return {k: j[k] for k in JOINT_NAMES}, hints


# =========================================================================== body


@dataclass(frozen=True, eq=False)
class Body:
    """A posed body: the union of round cones and ellipsoids, and its true joints.

    Attributes
    ----------
    joints : dict name -> (3,) float64, world mm (API.md definitions), all 15.
    cones : (P, 8) float64: ax ay az bx by bz ra rb -- the convex hull of the spheres
        (a, ra) and (b, rb) (a capsule when ra == rb), world mm.
    ellipsoids : (Q, 15) float64: centre (3), axes (3x3, rows = unit axes), semi-axes (3).
    cone_parts, ellipsoid_parts : names of the body part each primitive belongs to.
    """

    joints: dict[str, np.ndarray]
    cones: np.ndarray
    ellipsoids: np.ndarray
    cone_parts: tuple[str, ...]
    ellipsoid_parts: tuple[str, ...]
    subject: Subject = field(default_factory=Subject)
    pose: str = ""

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) world corners (mm) of the axis-aligned bounding box."""
        lo, hi = _prim_aabbs(self.cones, self.ellipsoids)
        return lo.min(axis=0), hi.max(axis=0)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: which world points (N, 3) lie inside the body (exact)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return _inside_kernel(pts, self.cones, self.ellipsoids)

    def translated(self, offset: Any) -> Body:
        """The same body moved by ``offset`` (3,) mm."""
        off = np.asarray(offset, dtype=np.float64)
        cones = self.cones.copy()
        cones[:, 0:3] += off
        cones[:, 3:6] += off
        ells = self.ellipsoids.copy()
        ells[:, 0:3] += off
        return replace(self, joints={k: p + off for k, p in self.joints.items()}, cones=cones, ellipsoids=ells)

    def subset(self, parts: Iterable[str]) -> Body:
        """Only the primitives of the named parts (e.g. "left_forearm", "left_hand")."""
        parts = set(parts)
        ci = [i for i, p in enumerate(self.cone_parts) if p in parts]
        ei = [i for i, p in enumerate(self.ellipsoid_parts) if p in parts]
        return replace(
            self,
            cones=self.cones[ci].reshape(-1, 8),
            ellipsoids=self.ellipsoids[ei].reshape(-1, 15),
            cone_parts=tuple(self.cone_parts[i] for i in ci),
            ellipsoid_parts=tuple(self.ellipsoid_parts[i] for i in ei),
        )

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self.cone_parts + self.ellipsoid_parts))

    def sample_inside(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """(n, 3) points drawn inside the primitives (roughly uniformly per primitive)."""
        rng = _rng(rng)
        out = []
        n_prims = len(self.cones) + len(self.ellipsoids)
        per = max(1, n // max(1, n_prims) + 1)
        for c in self.cones:
            a, b, ra, rb = c[0:3], c[3:6], c[6], c[7]
            t = rng.uniform(0, 1, per)
            r = (ra + t * (rb - ra)) * np.cbrt(rng.uniform(0, 1, per))
            d = rng.normal(size=(per, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            out.append(a + t[:, None] * (b - a) + r[:, None] * d)
        for e in self.ellipsoids:
            c, A, s = e[0:3], e[3:12].reshape(3, 3), e[12:15]
            d = rng.normal(size=(per, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            y = d * np.cbrt(rng.uniform(0, 1, per))[:, None]
            out.append(c + (y * s) @ A)
        pts = np.concatenate(out)
        return pts[rng.permutation(len(pts))[:n]]


def _frame(up: np.ndarray, left: np.ndarray) -> np.ndarray:
    """Rows (left, forward, up): orthonormal, right-handed (forward = left x up)."""
    u = _unit(up)
    lft = _orth(left, u)
    return np.stack([lft, np.cross(lft, u), u])


def body_from_joints(
    joints: dict[str, Any],
    subject: Subject | None = None,
    hints: dict[str, Any] | None = None,
    pose: str = "",
) -> Body:
    """Flesh out a 15-joint skeleton (mm) with the primitives of ``subject``'s build.

    Bone lengths are taken from the joints themselves; ``subject`` sets stature-relative
    widths and the hand/foot sizes. ``hints`` may give part frames (keys of
    :class:`Pose` vectors plus ``chest_base``, ``hip_mid``); missing ones are inferred
    from the joints (pelvis left = left hip - right hip, facing = left x up, feet flat
    and pointing forward, hands along the forearms).
    """
    subject = subject or Subject()
    hints = dict(hints or {})
    J = {k: np.asarray(joints[k], dtype=np.float64) for k in JOINT_NAMES}
    H, b = subject.height, subject.build
    hip_mid = hints.get("hip_mid", 0.5 * (J["left_hip"] + J["right_hip"]))
    pl = hints.get("pelvis_left", _unit(J["left_hip"] - J["right_hip"]))
    pu = hints.get("pelvis_up", _orth(J["torso"] - hip_mid, _unit(pl)))
    chest_base = hints.get("chest_base", J["torso"] + 0.386 * (J["neck"] - J["torso"]))
    cu = hints.get("chest_up", _unit(J["neck"] - chest_base))
    cl = hints.get("chest_left", _unit(J["left_shoulder"] - J["right_shoulder"]))
    hu = hints.get("head_up", _unit(J["head"] - J["neck"]))
    pel, che = _frame(pu, pl), _frame(cu, cl)
    hf = hints.get("head_fwd", che[1])
    head = _frame(hu, np.cross(hu, _orth(hf, _unit(hu))))
    fwd_flat = _orth(pel[1], UP) if abs(np.dot(pel[1], UP)) < 0.95 else _orth(che[1], UP)

    cones: list[tuple[str, np.ndarray, np.ndarray, float, float]] = []
    ells: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = []

    def cone(part: str, a: np.ndarray, bb: np.ndarray, ra: float, rb: float) -> None:
        cones.append((part, a, bb, ra, rb))

    def ell(part: str, c: np.ndarray, axes: np.ndarray, semi: tuple[float, float, float]) -> None:
        ells.append((part, c, axes, np.asarray(semi, dtype=np.float64)))

    # Trunk: pelvis, abdomen and chest ellipsoids (chest ~0.19 H wide, ~0.12 H deep).
    ell("pelvis", hip_mid + 0.012 * H * pel[2] - 0.008 * H * pel[1], pel,
        (0.098 * H * b, 0.066 * H * b, 0.072 * H))
    abd = _frame(pel[2] + che[2], pel[0] + che[0])
    ell("abdomen", 0.5 * (J["torso"] + chest_base) + 0.004 * H * abd[1], abd,
        (0.084 * H * b, 0.058 * H * b**1.3, 0.085 * H))
    ell("chest", J["neck"] - 0.10 * H * che[2] + 0.004 * H * che[1], che,
        (0.095 * H * b, 0.060 * H * b, 0.112 * H))
    neck_r = 0.033 * H * math.sqrt(b)
    cone("neck", J["neck"] - 0.03 * H * che[2], J["head"] - 0.035 * H * head[2], neck_r, neck_r * 0.95)
    ell("head", J["head"] + 0.006 * H * head[1], head, (0.045 * H, 0.055 * H, 0.064 * H))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        sh, el, wr = J[f"{side}_shoulder"], J[f"{side}_elbow"], J[f"{side}_wrist"]
        hp, kn, an = J[f"{side}_hip"], J[f"{side}_knee"], J[f"{side}_ankle"]
        cone(f"{side}_clavicle", J["neck"] - 0.015 * H * che[2] + sign * 0.02 * H * che[0], sh,
             0.033 * H * b, 0.031 * H * b)
        cone(f"{side}_upper_arm", sh, el, 0.029 * H * b, 0.021 * H * b)
        cone(f"{side}_forearm", el, wr, 0.021 * H * b, 0.0155 * H * b)
        hd = _unit(hints.get(f"{side}_hand", wr - el))
        hand = subject.p("hand")
        hb = math.sqrt(b)
        cone(f"{side}_hand", wr + 0.012 * H * hd, wr + (hand - 0.012 * H) * hd, 0.017 * H * hb, 0.012 * H * hb)
        cone(f"{side}_thigh", hp, kn, 0.050 * H * b, 0.031 * H * b)
        cone(f"{side}_shank", kn, an, 0.031 * H * b, 0.019 * H * b)
        ff = _unit(hints.get(f"{side}_foot_fwd", fwd_flat))
        fu = _orth(np.asarray(hints.get(f"{side}_foot_up", UP), dtype=np.float64), ff)
        ah = subject.p("ankle_height")
        foot = subject.p("foot")
        r_heel, r_toe = 0.0195 * H, 0.016 * H
        heel = an - (ah - r_heel) * fu - (0.032 * H - r_heel) * ff
        toe = heel + (foot - r_heel - r_toe) * ff + (r_heel - r_toe) * fu
        cone(f"{side}_foot", heel, toe, r_heel, r_toe)
        fl = np.cross(fu, ff)  # foot frame rows (left, fwd, up) -- lateral axis sign irrelevant
        ell(f"{side}_foot", an + 0.06 * H * ff - (ah - 0.019 * H) * fu, np.stack([fl, ff, fu]),
            (0.027 * H * b**0.3, 0.05 * H, 0.019 * H))  # forefoot, ~0.055 H wide

    cone_arr = np.array([[*a, *bb, ra, rb] for _, a, bb, ra, rb in cones], dtype=np.float64)
    ell_arr = np.array([[*c, *ax.ravel(), *s] for _, c, ax, s in ells], dtype=np.float64)
    return Body(
        joints=J,
        cones=cone_arr.reshape(-1, 8),
        ellipsoids=ell_arr.reshape(-1, 15),
        cone_parts=tuple(c[0] for c in cones),
        ellipsoid_parts=tuple(e[0] for e in ells),
        subject=subject,
        pose=pose,
    )


def posed_body(
    pose: str | Pose = "stand",
    subject: Subject | None = None,
    rng: np.random.Generator | int | None = None,
    yaw_deg: float = 0.0,
) -> Body:
    """A body in ``pose`` (a parametric name, a ``"source:clip[:frame]"`` name -- see
    :func:`load_pose` -- or a :class:`Pose`) on ``subject`` (default: average adult;
    ``"random"``: :meth:`Subject.random` from ``rng``), turned by ``yaw_deg`` about +Z.

    Parametric poses stand with the lowest body point on the floor (z = 0), the hip
    midpoint above the origin; mocap frames keep the clip's root position (scaled to
    the subject's leg length, rotated by ``yaw_deg``), lifted when the retargeted body
    would reach below the floor.
    """
    rng = _rng(rng)
    if isinstance(subject, str):
        if subject != "random":
            raise ValueError(f"subject must be a Subject, None or 'random', got {subject!r}")
        subject = Subject.random(rng)
    subject = subject or Subject()
    p = load_pose(pose) if isinstance(pose, str) else pose
    if yaw_deg:
        p = p.rotated(yaw_deg)
    joints, hints = _skeleton(p, subject)
    body = body_from_joints(joints, subject, hints, pose=p.name)
    lowest = body.bounds()[0][2]
    if p.root is None or lowest < 0.0:  # stand on the floor; mocap may not sink through it
        body = body.translated([0.0, 0.0, -lowest])
    return body


# =========================================================================== mocap


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions w x y z -> (..., 3, 3) rotation matrices."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F,) angles about a fixed unit axis -> (F, 3, 3)."""
    half = 0.5 * np.asarray(angle)
    q = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis[None, :]], axis=1)
    return _quat_to_matrix(q)


# DeepMimic: x forward, y up, z = subject's right.  Rig: forward +Y, up +Z, right +X.
_DM_TO_RIG = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# CMU BVH: z forward, y up, x = subject's left.  Rig: forward +Y, up +Z, left -X.
_BVH_TO_RIG = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
CMU_UNIT_M = 0.056444  # 1 CMU unit = 0.45 inch... x 0.056444 -> metres (SOURCE.txt)

_DM_LAYOUT = (  # (joint, dof) in frame order after dt, root pos, root quat
    ("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4),
    ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1),
    ("left_ankle", 4), ("left_shoulder", 4), ("left_elbow", 1),
)  # fmt: skip


def deepmimic_dir() -> Path | None:
    """Folder with ``humanoid3d_character.json`` and ``motions/`` (shared data, else bundled)."""
    for d in (SHARED_DATA / "deepmimic_humanoid3d", _PACKAGE_DATA / "motions" / "deepmimic"):
        if (d / "humanoid3d_character.json").is_file():
            return d
    return None


def cmu_bvh_dir() -> Path | None:
    d = SHARED_DATA / "cmu_bvh_131"
    return d if d.is_dir() else None


def _find_clip(source: str, clip: str) -> Path:
    if source == "deepmimic":
        roots = [d / "motions" for d in (SHARED_DATA / "deepmimic_humanoid3d", _PACKAGE_DATA / "motions" / "deepmimic")]
        names = [f"humanoid3d_{clip}.txt", clip]
    else:
        roots = [SHARED_DATA / "cmu_bvh_131", _PACKAGE_DATA / "motions"]
        names = [f"{clip}.bvh", clip]
    for r in roots:
        for n in names:
            if (r / n).is_file():
                return r / n
    raise FileNotFoundError(f"no {source} clip {clip!r} (looked in {', '.join(map(str, roots))})")


def _stance_root(hip_mid: np.ndarray, ankles: np.ndarray, leg: float) -> np.ndarray:
    """Pose.root for each frame: hip midpoint / leg length, z above the standing ankle height."""
    stance = float(np.percentile(ankles[..., 2].min(axis=1), 5))
    root = hip_mid.copy()
    root[:, 2] -= stance
    return root / leg


def _poses_from_positions(
    name: str, P: dict[str, np.ndarray], frames: dict[str, np.ndarray], leg: float
) -> list[Pose]:
    """Poses from per-frame rig-frame joint positions (F, 3) and part frames (F, 3)."""

    def u(v: np.ndarray) -> np.ndarray:
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    V: dict[str, np.ndarray] = dict(frames)
    for side in SIDES:
        V[f"{side}_thigh"] = u(P[f"{side}_knee"] - P[f"{side}_hip"])
        V[f"{side}_shank"] = u(P[f"{side}_ankle"] - P[f"{side}_knee"])
        V[f"{side}_upper_arm"] = u(P[f"{side}_elbow"] - P[f"{side}_shoulder"])
        V[f"{side}_forearm"] = u(P[f"{side}_wrist"] - P[f"{side}_elbow"])
    hip_mid = 0.5 * (P["left_hip"] + P["right_hip"])
    ankles = np.stack([P["left_ankle"], P["right_ankle"]], axis=1)
    root = _stance_root(hip_mid, ankles, leg)
    n = len(hip_mid)
    return [Pose(f"{name}:{i}", {k: v[i] for k, v in V.items()}, root[i]) for i in range(n)]


@lru_cache(maxsize=32)
def _deepmimic_clip(path: str, character: str) -> tuple[Pose, ...]:
    skel = json.loads(Path(character).read_text())["Skeleton"]["Joints"]
    joints = {j["Name"]: j for j in skel}
    frames = np.asarray(json.loads(Path(path).read_text())["Frames"], dtype=np.float64)
    if frames.ndim != 2 or frames.shape[1] != 44:
        raise ValueError(f"{path}: expected 44 numbers per frame, got {frames.shape}")
    F = len(frames)
    pos = {"root": frames[:, 1:4]}
    rot = {"root": _quat_to_matrix(frames[:, 4:8])}
    i = 8
    local: dict[str, np.ndarray] = {}
    for name, dof in _DM_LAYOUT:
        if dof == 4:
            local[name] = _quat_to_matrix(frames[:, i : i + 4])
        else:  # revolute knee / elbow: about the local z axis
            local[name] = _axis_angle_matrix(np.array([0.0, 0.0, 1.0]), frames[:, i])
        i += dof
    by_id = sorted(skel, key=lambda j: j["ID"])
    for j in by_id[1:]:
        name, parent = j["Name"], by_id[j["Parent"]]["Name"]
        off = np.array([j["AttachX"], j["AttachY"], j["AttachZ"]])
        pos[name] = pos[parent] + rot[parent] @ off
        rot[name] = rot[parent] @ local.get(name, np.broadcast_to(np.eye(3), (F, 3, 3)))
    M = _DM_TO_RIG
    P = {k: v @ M.T for k, v in pos.items()}
    Rw = {k: M @ v for k, v in rot.items()}  # world axes of each joint frame, rig coords
    fr = {
        "pelvis_up": Rw["root"][:, :, 1], "pelvis_left": -Rw["root"][:, :, 2],
        "chest_up": Rw["chest"][:, :, 1], "chest_left": -Rw["chest"][:, :, 2],
        "head_up": Rw["neck"][:, :, 1], "head_fwd": Rw["neck"][:, :, 0],
    }  # fmt: skip
    for side in SIDES:
        fr[f"{side}_hand"] = -Rw[f"{side}_elbow"][:, :, 1]  # wrist is fixed to the forearm
        fr[f"{side}_foot_fwd"] = Rw[f"{side}_ankle"][:, :, 0]  # foot box along local x
        fr[f"{side}_foot_up"] = Rw[f"{side}_ankle"][:, :, 1]
    leg = abs(joints["right_knee"]["AttachY"]) + abs(joints["right_ankle"]["AttachY"])
    name = f"deepmimic:{Path(path).stem.removeprefix('humanoid3d_')}"
    return tuple(_poses_from_positions(name, P, fr, leg))


# ---------------------------------------------------------------- BVH


@dataclass
class BVH:
    """A parsed BVH file: joint tree, offsets, channels and the motion matrix."""

    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3)
    channels: list[list[str]]
    end_sites: dict[int, np.ndarray]  # joint index -> end-site offset
    motion: np.ndarray  # (F, C)
    frame_time: float

    def forward_kinematics(self, frames: slice | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World positions (F, J, 3) and rotations (F, J, 3, 3) in the file's units/frame."""
        mot = self.motion if frames is None else self.motion[frames]
        F, J = len(mot), len(self.names)
        pos = np.zeros((F, J, 3))
        rot = np.zeros((F, J, 3, 3))
        col = 0
        for j in range(J):
            local_r = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
            trans = np.broadcast_to(self.offsets[j], (F, 3)).copy()
            for ch in self.channels[j]:
                v = mot[:, col]
                col += 1
                axis = "XYZ".index(ch[0].upper())
                if ch.lower().endswith("position"):
                    trans[:, axis] += v
                else:  # channels compose left to right (intrinsic order)
                    e = np.zeros(3)
                    e[axis] = 1.0
                    local_r = local_r @ _axis_angle_matrix(e, np.radians(v))
            p = self.parents[j]
            if p < 0:
                pos[:, j], rot[:, j] = trans, local_r
            else:
                pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", rot[:, p], trans)
                rot[:, j] = rot[:, p] @ local_r
        return pos, rot


def parse_bvh(text: str) -> BVH:
    """Parse BVH text (HIERARCHY + MOTION)."""
    tokens = text.split()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    end_sites: dict[int, np.ndarray] = {}
    stack: list[int] = []
    i = 0
    pending: str | None = None
    in_end = False
    while i < len(tokens):
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            pending = tokens[i + 1]
            i += 2
        elif tok == "End":
            in_end = True
            i += 2
        elif tok == "{":
            if in_end:
                stack.append(-1)
            else:
                names.append(pending or f"joint{len(names)}")
                parents.append(next((s for s in reversed(stack) if s >= 0), -1))
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                stack.append(len(names) - 1)
            i += 1
        elif tok == "}":
            top = stack.pop()
            if top < 0:
                in_end = False
            i += 1
        elif tok == "OFFSET":
            off = [float(t) for t in tokens[i + 1 : i + 4]]
            if in_end:
                end_sites[next(s for s in reversed(stack) if s >= 0)] = np.array(off)
            else:
                offsets[stack[-1]] = off
            i += 4
        elif tok == "CHANNELS":
            n = int(tokens[i + 1])
            channels[stack[-1]] = tokens[i + 2 : i + 2 + n]
            i += 2 + n
        elif tok == "MOTION":
            break
        else:
            i += 1
    m = re.search(r"Frames:\s*(\d+)\s*Frame Time:\s*([0-9.eE+-]+)", text)
    if not m:
        raise ValueError("BVH without a MOTION section")
    n_frames, frame_time = int(m.group(1)), float(m.group(2))
    body = text[m.end() :].split()
    n_ch = sum(len(c) for c in channels)
    data = np.asarray(body[: n_frames * n_ch], dtype=np.float64).reshape(n_frames, n_ch)
    return BVH(names, parents, np.asarray(offsets), channels, end_sites, data, frame_time)


# CMU (cgspeed) joint names -> ours; "Neck"-based neck point is set below.
_CMU_MAP = {
    "left_hip": "LeftHip", "left_knee": "LeftKnee", "left_ankle": "LeftAnkle",
    "right_hip": "RightHip", "right_knee": "RightKnee", "right_ankle": "RightAnkle",
    "left_shoulder": "LeftShoulder", "left_elbow": "LeftElbow", "left_wrist": "LeftWrist",
    "right_shoulder": "RightShoulder", "right_elbow": "RightElbow", "right_wrist": "RightWrist",
}  # fmt: skip


@lru_cache(maxsize=8)
def _bvh_clip(path: str, step: int) -> tuple[Pose, ...]:
    bvh = parse_bvh(Path(path).read_text())
    pos, rot = bvh.forward_kinematics(slice(None, None, step))
    idx = {n: i for i, n in enumerate(bvh.names)}
    missing = [n for n in [*_CMU_MAP.values(), "Chest2", "lowerneck", "Neck", "Head", "LeftToe",
                           "RightToe", "LFingers", "RFingers"] if n not in idx]  # fmt: skip
    if missing:
        raise ValueError(f"{path}: not a CMU-style skeleton, missing joints {missing}")
    M = _BVH_TO_RIG * CMU_UNIT_M  # rig frame, metres (later divided by the leg length)
    P = {ours: pos[:, idx[theirs]] @ M.T for ours, theirs in _CMU_MAP.items()}
    g = {n: pos[:, idx[n]] @ M.T for n in ("Chest2", "lowerneck", "Neck", "LeftToe", "RightToe",
                                           "LFingers", "RFingers")}  # fmt: skip

    def u(v: np.ndarray) -> np.ndarray:
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    hip_mid = 0.5 * (P["left_hip"] + P["right_hip"])
    sh_mid = 0.5 * (P["left_shoulder"] + P["right_shoulder"])
    # Our neck: on the spine (lowerneck -> Neck) at the height of the shoulder joints.
    axis = u(g["Neck"] - g["lowerneck"])
    along = np.einsum("fi,fi->f", sh_mid - g["lowerneck"], axis)
    neck = g["lowerneck"] + along[:, None] * axis
    head_rot = np.einsum("ij,fjk->fik", _BVH_TO_RIG, rot[:, idx["Head"]])  # rig <- head frame
    head_up = u(head_rot @ _unit(bvh.end_sites.get(idx["Head"], np.array([0.0, 1.0, 0.0]))))
    fr = {
        "pelvis_up": u(g["Chest2"] - hip_mid), "pelvis_left": u(P["left_hip"] - P["right_hip"]),
        "chest_up": u(neck - g["Chest2"]), "chest_left": u(P["left_shoulder"] - P["right_shoulder"]),
        "head_up": head_up,
        "head_fwd": head_rot[:, :, 2],
    }  # fmt: skip
    for side, cap, short in (("left", "Left", "L"), ("right", "Right", "R")):
        fr[f"{side}_hand"] = u(g[f"{short}Fingers"] - P[f"{side}_wrist"])
        a = idx[f"{cap}Ankle"]
        toe_rest = bvh.offsets[idx[f"{cap}Toe"]].copy()
        toe_rest[1] = 0.0  # the rest pose stands on flat feet (y up)
        ankle_rot = np.einsum("ij,fjk->fik", _BVH_TO_RIG, rot[:, a])
        fr[f"{side}_foot_fwd"] = u(ankle_rot @ u(toe_rest))
        fr[f"{side}_foot_up"] = ankle_rot[:, :, 1]
    P["neck"] = neck
    legs = [np.linalg.norm(P[f"{s}_knee"] - P[f"{s}_hip"], axis=1)
            + np.linalg.norm(P[f"{s}_ankle"] - P[f"{s}_knee"], axis=1) for s in SIDES]  # fmt: skip
    leg = float(np.median(np.concatenate(legs)))
    return tuple(_poses_from_positions(f"cmu:{Path(path).stem}", P, fr, leg))


def clip_frames(name: str, source: str = "deepmimic", step: int = 1) -> list[Pose]:
    """Every ``step``-th frame of a mocap clip as :class:`Pose` objects in the rig frame
    (Z up; the clip's own rest facing -- DeepMimic +x, CMU +z -- becomes +Y).

    ``source`` "deepmimic": ``name`` is a clip such as "walk", "kick" (see
    ../shared/data/deepmimic_humanoid3d beside the repo; "walk" and "kick" are also bundled).
    ``source`` "cmu": a CMU BVH file stem such as "131_01". Use :meth:`Pose.joints` for
    joint dicts and :func:`posed_body` for bodies. Raises FileNotFoundError when the clip
    is absent.
    """
    if source == "deepmimic":
        d = deepmimic_dir()
        if d is None:
            raise FileNotFoundError("DeepMimic humanoid3d_character.json not found")
        poses = _deepmimic_clip(str(_find_clip(source, name)), str(d / "humanoid3d_character.json"))
        return list(poses[::step])
    if source in ("cmu", "bvh"):
        return list(_bvh_clip(str(_find_clip("cmu", name)), step))
    raise ValueError(f"unknown source {source!r}; use 'deepmimic' or 'cmu'")


def clip_joints(
    name: str, source: str = "deepmimic", subject: Subject | None = None, step: int = 1
) -> list[dict[str, np.ndarray]]:
    """The 15 ground-truth joints (mm) of every ``step``-th clip frame on ``subject``
    (the joints of :func:`posed_body` for each frame)."""
    return [posed_body(p, subject).joints for p in clip_frames(name, source, step)]


def load_pose(name: str) -> Pose:
    """A pose by name: a parametric pose ("walk", "kick", ...) or ``"source:clip[:frame]"``
    ("deepmimic:walk:12", "cmu:131_01:500"; a frame with a decimal point, "deepmimic:run:0.5",
    is a fraction of the clip; the default is the middle frame)."""
    if ":" not in name:
        return parametric_pose(name)
    parts = name.split(":")
    source, clip = parts[0], parts[1]
    frames = clip_frames(clip, source)
    if len(parts) < 3:
        k = len(frames) // 2
    elif "." in parts[2]:
        k = int(round(float(parts[2]) * (len(frames) - 1)))
    else:
        k = int(parts[2])
    return frames[k % len(frames)]


# =========================================================================== primitives


def _prim_aabbs(cones: np.ndarray, ells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-primitive AABB corners (cones first, then ellipsoids): lo, hi (P+Q, 3)."""
    lo_c = np.minimum(cones[:, 0:3] - cones[:, 6:7], cones[:, 3:6] - cones[:, 7:8])
    hi_c = np.maximum(cones[:, 0:3] + cones[:, 6:7], cones[:, 3:6] + cones[:, 7:8])
    A = ells[:, 3:12].reshape(-1, 3, 3)
    ext = np.sqrt(np.einsum("qki,qk->qi", A**2, ells[:, 12:15] ** 2))
    return np.concatenate([lo_c, ells[:, 0:3] - ext]), np.concatenate([hi_c, ells[:, 0:3] + ext])


@njit(cache=True)
def _cone_min(A: float, B: float, C: float) -> float:
    """min over t in [0, 1] of A t^2 + 2 B t + C."""
    f = min(C, A + 2.0 * B + C)
    if A > 0.0:
        t = -B / A
        if 0.0 < t < 1.0:
            f = min(f, C - B * B / A)
    return f


@njit(cache=True)
def _inside_one(x: float, y: float, z: float, cones: np.ndarray, ells: np.ndarray) -> bool:
    for i in range(cones.shape[0]):
        qx, qy, qz = x - cones[i, 0], y - cones[i, 1], z - cones[i, 2]
        ex, ey, ez = cones[i, 3] - cones[i, 0], cones[i, 4] - cones[i, 1], cones[i, 5] - cones[i, 2]
        ra = cones[i, 6]
        dr = cones[i, 7] - ra
        # |q - t e|^2 - (ra + t dr)^2 <= 0 for some t in [0, 1]
        A = ex * ex + ey * ey + ez * ez - dr * dr
        B = -(qx * ex + qy * ey + qz * ez) - ra * dr
        C = qx * qx + qy * qy + qz * qz - ra * ra
        if _cone_min(A, B, C) <= 0.0:
            return True
    for i in range(ells.shape[0]):
        dx, dy, dz = x - ells[i, 0], y - ells[i, 1], z - ells[i, 2]
        s = 0.0
        for k in range(3):
            v = (ells[i, 3 + 3 * k] * dx + ells[i, 4 + 3 * k] * dy + ells[i, 5 + 3 * k] * dz) / ells[i, 12 + k]
            s += v * v
        if s <= 1.0:
            return True
    return False


@njit(cache=True)
def _inside_kernel(pts: np.ndarray, cones: np.ndarray, ells: np.ndarray) -> np.ndarray:
    out = np.zeros(pts.shape[0], dtype=np.bool_)
    for n in range(pts.shape[0]):
        out[n] = _inside_one(pts[n, 0], pts[n, 1], pts[n, 2], cones, ells)
    return out


@njit(cache=True)
def _voxel_kernel(occ, origin, vs, cones, ells, lo, hi):
    nz, ny, nx = occ.shape
    n_c = cones.shape[0]
    for p in range(lo.shape[0]):
        i0 = max(0, int(math.floor((lo[p, 0] - origin[0]) / vs)))
        i1 = min(nx - 1, int(math.ceil((hi[p, 0] - origin[0]) / vs)))
        j0 = max(0, int(math.floor((lo[p, 1] - origin[1]) / vs)))
        j1 = min(ny - 1, int(math.ceil((hi[p, 1] - origin[1]) / vs)))
        k0 = max(0, int(math.floor((lo[p, 2] - origin[2]) / vs)))
        k1 = min(nz - 1, int(math.ceil((hi[p, 2] - origin[2]) / vs)))
        c = cones[p : p + 1] if p < n_c else cones[0:0]
        e = ells[p - n_c : p - n_c + 1] if p >= n_c else ells[0:0]
        for k in range(k0, k1 + 1):
            z = origin[2] + k * vs
            for j in range(j0, j1 + 1):
                y = origin[1] + j * vs
                for i in range(i0, i1 + 1):
                    if not occ[k, j, i]:
                        if _inside_one(origin[0] + i * vs, y, z, c, e):
                            occ[k, j, i] = True


def voxelize_body(
    body: Body, voxel_size: float = 10.0, margin: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Exact occupancy of the voxel centres inside ``body`` (no cameras).

    Returns ``occupancy`` bool (nz, ny, nx) indexed [z, y, x] and ``origin`` (3,) the
    world xyz (mm) of voxel [0, 0, 0]'s centre; ``margin`` empty voxels pad each side.
    """
    lo, hi = body.bounds()
    origin = np.floor(lo / voxel_size) * voxel_size - margin * voxel_size
    shape_xyz = np.ceil((hi - origin) / voxel_size).astype(int) + margin + 1
    occ = np.zeros((shape_xyz[2], shape_xyz[1], shape_xyz[0]), dtype=np.bool_)
    plo, phi = _prim_aabbs(body.cones, body.ellipsoids)
    _voxel_kernel(occ, origin.astype(np.float64), float(voxel_size), body.cones, body.ellipsoids, plo, phi)
    return occ, origin.astype(np.float64)


# =========================================================================== rigs


def look_at(center: Any, target: Any, up: Any = UP) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV (x right, y down, z forward) R, t of a camera at ``center`` looking at ``target``."""
    c = np.asarray(center, dtype=np.float64)
    z = _unit(np.asarray(target, dtype=np.float64) - c)
    x = _unit(np.cross(z, np.asarray(up, dtype=np.float64)))
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ c


def ring_rig(
    n_cameras: int = 7,
    radius: float = 3500.0,
    heights: tuple[float, float] = (900.0, 2600.0),
    width: int = 640,
    height: int = 480,
    focal: float | None = None,
    distortion: bool = False,
    rng: np.random.Generator | int | None = None,
    target: Any = (0.0, 0.0, 900.0),
    jitter: bool = True,
) -> Rig:
    """A ring of ``n_cameras`` cameras (names cam1..camN, mm, +Z up) around ``target``.

    Cameras sit at ``radius`` (+-5 %) from the vertical axis through ``target``, evenly
    spread in azimuth (+-8 deg jitter), at heights spread over ``heights``, looking at
    ``target`` (+-40 mm) with a little roll. ``focal`` (px) defaults to what frames a
    2.1 m tall column at ``radius`` in the image height. ``distortion`` draws realistic
    OpenCV coefficients (k1 in [-0.2, 0.1], k2 in [-0.05, 0.1], p1, p2 in +-1e-3,
    k3 in +-0.02); the principal point moves up to +-1.5 % of the image size.
    """
    rng = _rng(rng)
    if n_cameras < 1:
        raise ValueError("n_cameras must be >= 1")
    tgt = np.asarray(target, dtype=np.float64)
    f_base = focal if focal is not None else 0.92 * height * radius / 2100.0
    hs = np.linspace(heights[0], heights[1], n_cameras) if n_cameras > 1 else np.array([np.mean(heights)])
    hs = hs[rng.permutation(n_cameras)] if jitter else hs
    cams = []
    for i in range(n_cameras):
        az = 2 * math.pi * i / n_cameras + (math.radians(rng.uniform(-8, 8)) if jitter else 0.0)
        r = radius * (rng.uniform(0.95, 1.05) if jitter else 1.0)
        c = np.array([tgt[0] + r * math.cos(az), tgt[1] + r * math.sin(az), hs[i]])
        aim = tgt + (rng.uniform(-40, 40, 3) if jitter else 0.0)
        R, _ = look_at(c, aim)
        if jitter:  # a little roll about the optical axis
            R = _rodrigues(np.array([0.0, 0.0, math.radians(rng.uniform(-2, 2))])) @ R
        t = -R @ c
        f = f_base * (rng.uniform(0.95, 1.05) if jitter else 1.0)
        pp = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
        if jitter:
            pp += rng.uniform(-0.015, 0.015, 2) * [width, height]
        K = np.array([[f, 0.0, pp[0]], [0.0, f * (rng.uniform(0.998, 1.002) if jitter else 1.0), pp[1]], [0, 0, 1]])
        dist = np.zeros(8)
        if distortion:
            dist[:5] = [rng.uniform(-0.2, 0.1), rng.uniform(-0.05, 0.1), rng.uniform(-1e-3, 1e-3),
                        rng.uniform(-1e-3, 1e-3), rng.uniform(-0.02, 0.02)]  # fmt: skip
        cams.append(Camera(f"cam{i + 1}", width, height, K, dist, R, t))
    return Rig(tuple(cams), "mm", UP.copy())


def calibration_error(
    rig: Rig,
    rot_deg: float = 0.3,
    trans_mm: float = 5.0,
    rng: np.random.Generator | int | None = None,
    focal_frac: float = 0.0,
) -> Rig:
    """The rig with each camera's pose perturbed: a random rotation of RMS angle
    ``rot_deg`` and a centre shift of RMS length ``trans_mm`` (and focal length scaled
    by ``1 + N(0, focal_frac)``) -- what a slightly stale calibration looks like."""
    rng = _rng(rng)
    out = []
    for c in rig.cameras:
        dR = _rodrigues(rng.normal(size=3) * math.radians(rot_deg) / math.sqrt(3))
        R = dR @ c.R
        center = c.center + rng.normal(size=3) * trans_mm / math.sqrt(3)
        K = c.K.copy()
        if focal_frac:
            s = 1.0 + rng.normal() * focal_frac
            K[0, 0] *= s
            K[1, 1] *= s
        out.append(Camera(c.name, c.width, c.height, K, c.dist.copy(), R, -R @ center))
    return Rig(tuple(out), rig.units, rig.up.copy())


# =========================================================================== rendering


@njit(cache=True)
def _render_kernel(mask, xn, yn, x0, y0, cones, ells, rects):
    """Ray-cast primitives (camera frame) through pixel centres with normalised (x, y)."""
    n_c = cones.shape[0]
    for p in range(rects.shape[0]):
        u0, u1, v0, v1 = rects[p, 0], rects[p, 1], rects[p, 2], rects[p, 3]
        if p < n_c:
            ax, ay, az = cones[p, 0], cones[p, 1], cones[p, 2]
            ex, ey, ez = cones[p, 3] - ax, cones[p, 4] - ay, cones[p, 5] - az
            ra = cones[p, 6]
            dr = cones[p, 7] - ra
            ee = ex * ex + ey * ey + ez * ez
            ae = ax * ex + ay * ey + az * ez
            aa = ax * ax + ay * ay + az * az
            for v in range(v0, v1):
                for u in range(u0, u1):
                    if mask[v, u]:
                        continue
                    x = xn[v - y0, u - x0]
                    y = yn[v - y0, u - x0]
                    n2 = x * x + y * y + 1.0
                    ad = ax * x + ay * y + az
                    ed = ex * x + ey * y + ez
                    # squared distance of the ray (line through 0 along d) to c(t), minus r(t)^2
                    A = ee - ed * ed / n2 - dr * dr
                    B = ae - ad * ed / n2 - ra * dr
                    C = aa - ad * ad / n2 - ra * ra
                    if _cone_min(A, B, C) <= 0.0:
                        mask[v, u] = True
        else:
            q = p - n_c
            # G = diag(1/s) A maps into the unit-sphere frame; o' = -G c
            g = np.empty((3, 3))
            for k in range(3):
                for m in range(3):
                    g[k, m] = ells[q, 3 + 3 * k + m] / ells[q, 12 + k]
            o0 = -(g[0, 0] * ells[q, 0] + g[0, 1] * ells[q, 1] + g[0, 2] * ells[q, 2])
            o1 = -(g[1, 0] * ells[q, 0] + g[1, 1] * ells[q, 1] + g[1, 2] * ells[q, 2])
            o2 = -(g[2, 0] * ells[q, 0] + g[2, 1] * ells[q, 1] + g[2, 2] * ells[q, 2])
            oo = o0 * o0 + o1 * o1 + o2 * o2
            for v in range(v0, v1):
                for u in range(u0, u1):
                    if mask[v, u]:
                        continue
                    x = xn[v - y0, u - x0]
                    y = yn[v - y0, u - x0]
                    w0 = g[0, 0] * x + g[0, 1] * y + g[0, 2]
                    w1 = g[1, 0] * x + g[1, 1] * y + g[1, 2]
                    w2 = g[2, 0] * x + g[2, 1] * y + g[2, 2]
                    ow = o0 * w0 + o1 * w1 + o2 * w2
                    if ow < 0.0 and ow * ow >= (oo - 1.0) * (w0 * w0 + w1 * w1 + w2 * w2):
                        mask[v, u] = True


def _to_camera(body: Body, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """The body's primitives in the camera frame (x right, y down, z forward)."""
    cones = body.cones.copy()
    cones[:, 0:3] = body.cones[:, 0:3] @ cam.R.T + cam.t
    cones[:, 3:6] = body.cones[:, 3:6] @ cam.R.T + cam.t
    ells = body.ellipsoids.copy()
    ells[:, 0:3] = body.ellipsoids[:, 0:3] @ cam.R.T + cam.t
    A = body.ellipsoids[:, 3:12].reshape(-1, 3, 3)
    ells[:, 3:12] = (A @ cam.R.T).reshape(-1, 9)  # rows: axes in camera coordinates
    return np.ascontiguousarray(cones), np.ascontiguousarray(ells)


def _pixel_rects(cones: np.ndarray, ells: np.ndarray, cam: Camera) -> np.ndarray:
    """(P+Q, 4) int [u0, u1, v0, v1) conservative pixel boxes of camera-frame primitives."""
    lo, hi = _prim_aabbs(cones, ells)
    if np.any(lo[:, 2] <= 1e-6):
        raise ValueError(f"camera {cam.name}: the body is not entirely in front of the camera")
    corners = np.stack(
        [np.stack([np.where(m & 1, hi[:, 0], lo[:, 0]), np.where(m & 2, hi[:, 1], lo[:, 1]),
                   np.where(m & 4, hi[:, 2], lo[:, 2])], -1) for m in range(8)], 1)  # fmt: skip
    xy = corners[..., :2] / corners[..., 2:3]
    nlo, nhi = xy.min(axis=1), xy.max(axis=1)  # boxes in the normalised image plane
    distorted = bool(np.any(cam.dist != 0.0))
    ns = 9 if distorted else 2
    s = np.linspace(0.0, 1.0, ns)
    # points on each box's boundary (exact extremes for the pinhole, sampled when distorted)
    bx = np.concatenate([s, s, np.zeros(ns), np.ones(ns)])
    by = np.concatenate([np.zeros(ns), np.ones(ns), s, s])
    px = nlo[:, 0:1] + bx * (nhi[:, 0:1] - nlo[:, 0:1])
    py = nlo[:, 1:2] + by * (nhi[:, 1:2] - nlo[:, 1:2])
    pts = np.stack([px.ravel(), py.ravel(), np.ones(px.size)], -1)
    uv = project_points_kernel(cam.K, cam.dist, np.eye(3), np.zeros(3), pts).reshape(len(lo), -1, 2)
    pad = 2.0 if distorted else 0.5
    u0 = np.floor(uv[..., 0].min(axis=1) - pad)
    u1 = np.ceil(uv[..., 0].max(axis=1) + pad) + 1
    v0 = np.floor(uv[..., 1].min(axis=1) - pad)
    v1 = np.ceil(uv[..., 1].max(axis=1) + pad) + 1
    r = np.stack([u0, u1, v0, v1], -1)
    r[:, 0:2] = np.clip(r[:, 0:2], 0, cam.width)
    r[:, 2:4] = np.clip(r[:, 2:4], 0, cam.height)
    return r.astype(np.int64)


_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-10)


def pixel_rays(cam: Camera, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised undistorted image coordinates (x, y) of the pixels (u, v) (same shape):
    the ray of a pixel is ``R.T @ (x, y, 1)`` from the camera centre."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if not np.any(cam.dist != 0.0):
        K = cam.K
        y = (v - K[1, 2]) / K[1, 1]
        return (u - K[0, 2] - K[0, 1] * y) / K[0, 0], y
    src = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(src, cam.K, cam.dist, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)
    return xy[:, 0].reshape(u.shape), xy[:, 1].reshape(u.shape)


def render_silhouette(body: Body, cam: Camera) -> np.ndarray:
    """bool (height, width): pixels whose centre's ray meets the body (exact)."""
    mask = np.zeros((cam.height, cam.width), dtype=np.bool_)
    if len(body.cones) + len(body.ellipsoids) == 0:
        return mask
    cones, ells = _to_camera(body, cam)
    rects = _pixel_rects(cones, ells, cam)
    keep = (rects[:, 1] > rects[:, 0]) & (rects[:, 3] > rects[:, 2])
    if not keep.any():
        return mask
    x0, x1 = int(rects[keep, 0].min()), int(rects[keep, 1].max())
    y0, y1 = int(rects[keep, 2].min()), int(rects[keep, 3].max())
    if not np.any(cam.dist != 0.0):
        uu, vv = np.meshgrid(np.arange(x0, x1, dtype=np.float64), np.arange(y0, y1, dtype=np.float64))
        xn, yn = pixel_rays(cam, uu, vv)
    else:  # undistort only the pixels some primitive's box covers
        need = np.zeros((y1 - y0, x1 - x0), dtype=np.bool_)
        for u0, u1, v0, v1 in rects[keep]:
            need[v0 - y0 : v1 - y0, u0 - x0 : u1 - x0] = True
        vv, uu = np.nonzero(need)
        xn = np.full(need.shape, np.nan)
        yn = np.full(need.shape, np.nan)
        xn[vv, uu], yn[vv, uu] = pixel_rays(cam, uu + float(x0), vv + float(y0))
    _render_kernel(mask, np.ascontiguousarray(xn), np.ascontiguousarray(yn), x0, y0, cones, ells, rects)
    return mask


def render_silhouettes(body: Body, rig: Rig) -> dict[str, np.ndarray]:
    """Exact silhouettes {camera name: bool (height, width)} of ``body`` in every camera.

    Each pixel centre's ray (through the camera's full OpenCV model: undistorted with
    ``cv2.undistortPoints``) is tested against every primitive whose projected box
    contains the pixel, so a pixel is foreground iff its ray meets the body. Rig units
    must be mm (the body's unit).
    """
    if rig.units != "mm":
        raise ValueError(f"synthetic bodies are in mm; rig units are {rig.units!r}")
    return {c.name: render_silhouette(body, c) for c in rig.cameras}


# =========================================================================== noise


def ragged_boundary(
    mask: np.ndarray, strength: float = 1.5, rng: np.random.Generator | int | None = None
) -> np.ndarray:
    """Move the boundary in and out by smooth noise of about ``strength`` px (segmentation jitter)."""
    rng = _rng(rng)
    if strength <= 0 or not mask.any():
        return mask.copy()
    m8 = mask.astype(np.uint8)
    sdf = cv2.distanceTransform(m8, cv2.DIST_L2, 5) - cv2.distanceTransform(1 - m8, cv2.DIST_L2, 5)
    noise = cv2.GaussianBlur(rng.normal(size=mask.shape).astype(np.float32), (0, 0), 2.0)
    noise *= strength / max(float(noise.std()), 1e-9)
    return (sdf + 0.5 + noise) > 0


def salt_and_pepper(
    mask: np.ndarray, strength: float = 0.002, rng: np.random.Generator | int | None = None
) -> np.ndarray:
    """Flip a fraction ``strength`` of all pixels (sensor / segmentation speckle)."""
    rng = _rng(rng)
    flip = rng.random(mask.shape) < strength
    return mask ^ flip


def holes(
    mask: np.ndarray, strength: float = 3, rng: np.random.Generator | int | None = None,
    radius_px: float = 5.0,
) -> np.ndarray:  # fmt: skip
    """Punch ``strength`` elliptical holes (radius ~``radius_px``) into the foreground
    (clothing that matches the background)."""
    rng = _rng(rng)
    out = mask.copy()
    fg = np.argwhere(mask)
    if len(fg) == 0:
        return out
    canvas = np.zeros(mask.shape, dtype=np.uint8)
    for _ in range(int(round(strength))):
        y, x = fg[rng.integers(len(fg))]
        axes = (max(1, int(radius_px * rng.uniform(0.5, 1.5))), max(1, int(radius_px * rng.uniform(0.5, 1.5))))
        cv2.ellipse(canvas, (int(x), int(y)), axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    out[canvas > 0] = False
    return out


def shadow_body(body: Body, strength: float = 1.0, rng: np.random.Generator | int | None = None) -> Body:
    """A flat ellipsoid on the floor under the feet, offset towards a random light
    direction: the shadow blob background subtraction keeps (``strength`` scales it)."""
    rng = _rng(rng)
    feet = np.array([body.joints["left_ankle"], body.joints["right_ankle"]])
    centre = feet.mean(axis=0)
    ang = rng.uniform(0, 2 * math.pi)
    H = body.subject.height
    d = np.array([math.cos(ang), math.sin(ang), 0.0])
    spread = float(np.linalg.norm(feet[0, :2] - feet[1, :2]))
    semi = np.array([0.5 * spread + 0.07 * H * strength, 0.05 * H * strength, 4.0])
    c = np.array([centre[0], centre[1], 2.0]) + d * 0.05 * H * strength
    axes = np.stack([d, np.cross(UP, d), UP])
    ell = np.array([[*c, *axes.ravel(), *semi]])
    return replace(body, cones=np.zeros((0, 8)), ellipsoids=ell, cone_parts=(), ellipsoid_parts=("shadow",))


def missing_limb(
    silhouettes: dict[str, np.ndarray],
    body: Body,
    rig: Rig,
    rng: np.random.Generator | int | None = None,
    camera: str | None = None,
    parts: tuple[str, ...] | None = None,
) -> dict[str, np.ndarray]:
    """Erase a distal limb (a forearm and hand, or a shank and foot; random unless
    ``parts`` is given) from one view (random unless ``camera``): the pixels only that
    limb covers drop out, as when it matches the background."""
    rng = _rng(rng)
    choices = [(f"{s}_forearm", f"{s}_hand") for s in SIDES] + [(f"{s}_shank", f"{s}_foot") for s in SIDES]
    parts = parts or choices[rng.integers(len(choices))]
    name = camera or rig.names[rng.integers(len(rig.names))]
    cam = rig.camera(name)
    limb = render_silhouette(body.subset(parts), cam)
    rest = render_silhouette(body.subset([p for p in body.parts if p not in parts]), cam)
    out = dict(silhouettes)
    out[name] = silhouettes[name] & ~(limb & ~rest)
    return out


NOISE_PRESETS: dict[str, dict[str, Any]] = {
    "clean": {},
    "mild": {"ragged": 1.0, "salt_pepper": 0.0005, "holes": 1, "calibration": [0.1, 2.0]},
    "realistic": {"ragged": 1.5, "salt_pepper": 0.001, "holes": 3, "shadow": 1.0, "calibration": [0.25, 4.0]},
    "hard": {"ragged": 2.5, "salt_pepper": 0.003, "holes": 6, "shadow": 1.3, "missing_limb": 1,
             "calibration": [0.5, 8.0]},
}  # fmt: skip


def apply_noise(
    silhouettes: dict[str, np.ndarray],
    body: Body,
    rig: Rig,
    noise: dict[str, Any] | str | None,
    rng: np.random.Generator | int | None = None,
) -> tuple[dict[str, np.ndarray], Rig]:
    """Apply a noise spec (a ``NOISE_PRESETS`` name or a dict of ``ragged`` px,
    ``salt_pepper`` fraction, ``holes`` count, ``shadow`` scale, ``missing_limb`` count,
    ``calibration`` [rot_deg, trans_mm]); returns noisy silhouettes and the (perturbed)
    rig a pipeline would be given. Silhouettes stay rendered with the true ``rig``."""
    rng = _rng(rng)
    spec = NOISE_PRESETS[noise] if isinstance(noise, str) else dict(noise or {})
    unknown = set(spec) - {"ragged", "salt_pepper", "holes", "shadow", "missing_limb", "calibration"}
    if unknown:
        raise ValueError(f"unknown noise keys {sorted(unknown)}")
    sil = {k: v.copy() for k, v in silhouettes.items()}
    if spec.get("shadow"):
        sh = render_silhouettes(shadow_body(body, spec["shadow"], rng), rig)
        sil = {k: v | sh[k] for k, v in sil.items()}
    for _ in range(int(spec.get("missing_limb", 0))):
        sil = missing_limb(sil, body, rig, rng)
    for k in sil:
        if spec.get("ragged"):
            sil[k] = ragged_boundary(sil[k], spec["ragged"], rng)
        if spec.get("holes"):
            sil[k] = holes(sil[k], spec["holes"], rng)
        if spec.get("salt_pepper"):
            sil[k] = salt_and_pepper(sil[k], spec["salt_pepper"], rng)
    out_rig = rig
    if spec.get("calibration"):
        rot, trans = spec["calibration"]
        out_rig = calibration_error(rig, rot, trans, rng)
    return sil, out_rig


# =========================================================================== captures


@dataclass(frozen=True, eq=False)
class Capture:
    """A synthetic capture: what a pipeline gets (``rig``, ``silhouettes``) and the truth.

    ``rig`` may carry calibration error; ``true_rig`` rendered the silhouettes.
    ``truth`` is the truth.json dict (joints as lists, metadata).
    """

    rig: Rig
    silhouettes: dict[str, np.ndarray]
    body: Body
    true_rig: Rig
    truth: dict[str, Any]

    @property
    def joints(self) -> dict[str, np.ndarray]:
        return self.body.joints

    def write(self, directory: str | Path) -> Path:
        return write_capture(directory, self.rig, self.silhouettes, self.truth)


def truth_dict(body: Body, **meta: Any) -> dict[str, Any]:
    """truth.json content: the 15 joints (mm) plus the subject and any metadata."""
    return {
        "units": "mm",
        "joint_names": list(JOINT_NAMES),
        "joints": {k: [float(x) for x in body.joints[k]] for k in JOINT_NAMES},
        "bones": [list(b) for b in BONES],
        "pose": body.pose,
        "subject": body.subject.to_dict(),
        "segment_lengths": body.subject.segment_lengths(),
        **meta,
    }


def human_hull(pose: str = "stand", n_cameras: int = 7, noisy: bool = False, seed: int = 0,
               resolution: int = 128):
    """(body, carved Hull) of a subject seen by a ring rig; ``noisy`` raggs the silhouettes
    (1.5 px).  The fixture the curve-skeleton tests and ``bench/skeleton.py`` share."""
    from worker.carve import carve_hull

    body = posed_body(pose, rng=seed)
    rig = ring_rig(n_cameras, rng=seed)
    sils = render_silhouettes(body, rig)
    if noisy:
        rng = np.random.default_rng(seed + 1)
        sils = {k: ragged_boundary(v, 1.5, rng) for k, v in sils.items()}
    return body, carve_hull(rig, sils, resolution)


def make_capture(
    pose: str | Pose = "walk",
    n_cameras: int = 7,
    noise: dict[str, Any] | str | None = None,
    seed: int = 0,
    subject: Subject | str | None = None,
    width: int = 640,
    height: int = 480,
    distortion: bool = False,
    yaw_deg: float = 0.0,
    radius: float = 3500.0,
    center: bool = True,
) -> Capture:
    """Render a synthetic capture, deterministic in its arguments.

    ``pose``: see :func:`posed_body`; ``subject``: a Subject, None (average adult) or
    "random" (drawn from ``seed``); ``noise``: see :func:`apply_noise`; ``center`` moves
    the hip midpoint over the origin (mocap frames wander). Cameras: :func:`ring_rig`
    aimed at the middle of the body's bounding box, zoomed out (focal x 0.85 steps) until
    no silhouette touches an image border.
    """
    rng = np.random.default_rng(seed)
    body = posed_body(pose, subject, rng, yaw_deg=yaw_deg)
    if center:
        hip_mid = 0.5 * (body.joints["left_hip"] + body.joints["right_hip"])
        body = body.translated([-hip_mid[0], -hip_mid[1], 0.0])
    lo, hi = body.bounds()
    target = 0.5 * (lo + hi)
    rig_seed = int(rng.integers(2**32))
    focal = 0.92 * height * radius / 2100.0
    for _ in range(8):  # zoom out until the whole body is inside every image
        rig = ring_rig(n_cameras, radius, width=width, height=height, focal=focal,
                       distortion=distortion, rng=rig_seed, target=target)  # fmt: skip
        sil = render_silhouettes(body, rig)
        if not any(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any() for m in sil.values()):
            break
        focal *= 0.85
    noisy, out_rig = apply_noise(sil, body, rig, noise, rng)
    noise_spec = NOISE_PRESETS[noise] if isinstance(noise, str) else dict(noise or {})
    truth = truth_dict(body, seed=seed, noise=noise if isinstance(noise, str) else noise_spec,
                       noise_spec=noise_spec, distortion=distortion, yaw_deg=yaw_deg,
                       true_rig=rig.to_dict() if out_rig is not rig else None)  # fmt: skip
    return Capture(out_rig, noisy, body, rig, truth)


def _dumps(obj: Any) -> str:
    """JSON with innermost lists on one line (readable rig.json / truth.json)."""
    text = json.dumps(obj, indent=1)
    return re.sub(r"\[\s+([^\[\]{}]*?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"


def write_capture(
    directory: str | Path,
    rig: Rig,
    silhouettes: dict[str, np.ndarray],
    truth: dict[str, Any] | None = None,
) -> Path:
    """Write ``rig.json``, ``<camera>.png`` (8-bit grey 0/255) and ``truth.json``.

    ``truth`` is a :func:`truth_dict` dict or a plain {joint: xyz} mapping.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    (d / "rig.json").write_text(_dumps(rig.to_dict()))
    for name, m in silhouettes.items():
        ok = cv2.imwrite(str(d / f"{name}.png"), np.where(m, 255, 0).astype(np.uint8),
                         [cv2.IMWRITE_PNG_COMPRESSION, 9])  # fmt: skip
        if not ok:
            raise OSError(f"could not write {d / f'{name}.png'}")
    if truth is not None:
        if "joints" not in truth:
            truth = {"units": rig.units, "joint_names": list(JOINT_NAMES),
                     "joints": {k: [float(x) for x in np.asarray(v)] for k, v in truth.items()}}  # fmt: skip
        (d / "truth.json").write_text(_dumps(truth))
    return d


def read_capture(directory: str | Path) -> tuple[Rig, dict[str, np.ndarray], dict[str, Any] | None]:
    """Read a capture folder: (rig, {camera: bool (h, w)}, truth dict or None).

    The truth's ``joints`` come back as (3,) float64 arrays.
    """
    d = Path(directory)
    rig = parse_rig(json.loads((d / "rig.json").read_text()))
    sil = {}
    for cam in rig.cameras:
        img = cv2.imread(str(d / f"{cam.name}.png"), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(d / f"{cam.name}.png")
        if img.shape != (cam.height, cam.width):
            raise ValueError(f"{cam.name}.png is {img.shape[::-1]}, camera says {(cam.width, cam.height)}")
        sil[cam.name] = img > 0
    truth = None
    if (d / "truth.json").is_file():
        truth = json.loads((d / "truth.json").read_text())
        truth["joints"] = {k: np.asarray(v, dtype=np.float64) for k, v in truth["joints"].items()}
    return rig, sil, truth


SAMPLE_DIR = _PACKAGE_DATA / "sample"
SAMPLE_ARGS: dict[str, Any] = {"pose": "walk", "n_cameras": 7, "noise": None, "seed": 7,
                               "width": 640, "height": 480}  # fmt: skip


def sample_capture() -> tuple[Rig, dict[str, np.ndarray], dict[str, Any] | None]:
    """The bundled sample capture (``worker/data/sample``): :func:`read_capture` of it."""
    return read_capture(SAMPLE_DIR)


def write_sample(directory: str | Path = SAMPLE_DIR) -> Path:
    """(Re)generate the bundled sample capture (deterministic)."""
    cap = make_capture(**SAMPLE_ARGS)
    return cap.write(directory)


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m worker.synthetic", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sample", help="write the bundled sample capture")
    s.add_argument("out", nargs="?", default=str(SAMPLE_DIR))
    c = sub.add_parser("capture", help="write a synthetic capture")
    c.add_argument("out")
    c.add_argument("--pose", default="walk", help="parametric name or source:clip[:frame]")
    c.add_argument("--cameras", type=int, default=7)
    c.add_argument("--noise", default="clean", help=f"one of {sorted(NOISE_PRESETS)}")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--subject", default=None, help="'random' for a random subject")
    c.add_argument("--distortion", action="store_true")
    c.add_argument("--yaw", type=float, default=0.0)
    args = ap.parse_args(argv)
    if args.cmd == "sample":
        print(write_sample(args.out))
    else:
        cap = make_capture(args.pose, args.cameras, args.noise, args.seed, args.subject,
                           distortion=args.distortion, yaw_deg=args.yaw)  # fmt: skip
        print(cap.write(args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
