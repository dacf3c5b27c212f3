"""Posed human bodies: subjects, poses, the body of round cones and ellipsoids, its truth.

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

Mocap clips are put on a subject by :mod:`hullskel.worker.synthetic.mocap`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from hullskel.worker.joint_set import JOINT_NAMES  # re-exported: the public vocabulary
from hullskel.worker.synthetic._common import UP, _orth, _rng, _rot_z, _unit
from numba import njit

PARAMETRIC_POSES: tuple[str, ...] = (
    "stand", "walk", "a_pose", "t_pose", "arms_up", "kick", "stoop", "crouch",
)  # fmt: skip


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

    @classmethod
    def stylised(cls, rng: np.random.Generator | int | None = None) -> Subject:
        """A figure far from the sheet's proportions (dev bodies: the stand-in for stylised
        meshes, never a test body): legs 0.70-0.80 of the sheet's for the stature, each arm
        bone 0.80-1.20, a head 1.3-1.6x as tall (``head_size`` scales the head ellipsoid's
        height; the neck-to-head-centre length and the head's top grow with it) and
        1.0-1.4x that as wide and deep (``head_width``, the factor of its other two axes:
        up to 2.2x the sheet's, a cartoon's head), the trunk taking the rest of the
        stature; stature 1.45-1.90 m, build 0.9-1.2. Rescaled so that the standing stature
        is exactly ``height``, as :meth:`random` is."""
        rng = _rng(rng)
        height = float(rng.uniform(1450.0, 1900.0))
        build = float(rng.uniform(0.9, 1.2))
        legs = float(rng.uniform(0.70, 0.80))
        head = float(rng.uniform(1.3, 1.6))
        head_width = head * float(rng.uniform(1.0, 1.4))
        d = DEFAULT_PROPORTIONS
        props = dict(d)
        props["thigh"] = d["thigh"] * legs * float(rng.uniform(0.97, 1.03))
        props["shank"] = d["shank"] * legs * float(rng.uniform(0.97, 1.03))
        props["upper_arm"] = d["upper_arm"] * float(rng.uniform(0.8, 1.2))
        props["forearm"] = d["forearm"] * float(rng.uniform(0.8, 1.2))
        props["head"] = d["head"] * head
        props["head_semi"] = d["head_semi"] * head
        props["head_size"] = head
        props["head_width"] = head_width
        rest = ("ankle_height", "shank", "thigh", "head", "head_semi")
        props["neck"] = 1.0 - sum(props[k] for k in rest)  # the trunk takes the rest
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
        vec[key] = _unit(
            np.asarray(spec.get(key, (0, 1, 0) if key == "head_fwd" else (0, 0, 1))) @ basis_c
        )
    vec["pelvis_left"] = _orth(left, vec["pelvis_up"])
    vec["chest_left"] = _orth(left, vec["chest_up"])
    vec["head_fwd"] = _orth(vec["head_fwd"], vec["head_up"])
    for side, sign in (("left", 1.0), ("right", -1.0)):
        basis = np.stack([sign * left, fwd, UP])
        s = {**spec.get("both", {}), **spec.get(side, {})}
        for key in _SIDE_KEYS:
            default = {
                "foot_fwd": (0.12, 1, 0),
                "foot_up": (0, 0, 1),
                "hand": s.get("forearm", (0, 0, -1)),
            }
            vec[f"{side}_{key}"] = _unit(
                np.asarray(s.get(key, default.get(key, (0, 0, -1)))) @ basis
            )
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
        j.update(
            {
                f"{side}_hip": hip,
                f"{side}_knee": knee,
                f"{side}_ankle": ankle,
                f"{side}_shoulder": shoulder,
                f"{side}_elbow": elbow,
                f"{side}_wrist": wrist,
            }
        )
    hints = {k: v[k] for k in v}
    hints.update(
        {"pelvis_left": pl, "chest_left": cl, "chest_base": chest_base, "hip_mid": hip_mid}
    )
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
        return replace(
            self, joints={k: p + off for k, p in self.joints.items()}, cones=cones, ellipsoids=ells
        )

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
    ell(
        "pelvis",
        hip_mid + 0.012 * H * pel[2] - 0.008 * H * pel[1],
        pel,
        (0.098 * H * b, 0.066 * H * b, 0.072 * H),
    )
    abd = _frame(pel[2] + che[2], pel[0] + che[0])
    ell(
        "abdomen",
        0.5 * (J["torso"] + chest_base) + 0.004 * H * abd[1],
        abd,
        (0.084 * H * b, 0.058 * H * b**1.3, 0.085 * H),
    )
    ell(
        "chest",
        J["neck"] - 0.10 * H * che[2] + 0.004 * H * che[1],
        che,
        (0.095 * H * b, 0.060 * H * b, 0.112 * H),
    )
    neck_r = 0.033 * H * math.sqrt(b)
    cone(
        "neck",
        J["neck"] - 0.03 * H * che[2],
        J["head"] - 0.035 * H * head[2],
        neck_r,
        neck_r * 0.95,
    )
    hs = subject.proportions.get("head_size", 1.0)  # 1 but for Subject.stylised's heads
    hw = subject.proportions.get("head_width", hs)  # ... and their width and depth
    ell(
        "head",
        J["head"] + 0.006 * H * hw * head[1],
        head,
        (0.045 * H * hw, 0.055 * H * hw, 0.064 * H * hs),
    )
    for side, sign in (("left", 1.0), ("right", -1.0)):
        sh, el, wr = J[f"{side}_shoulder"], J[f"{side}_elbow"], J[f"{side}_wrist"]
        hp, kn, an = J[f"{side}_hip"], J[f"{side}_knee"], J[f"{side}_ankle"]
        cone(
            f"{side}_clavicle",
            J["neck"] - 0.015 * H * che[2] + sign * 0.02 * H * che[0],
            sh,
            0.033 * H * b,
            0.031 * H * b,
        )
        cone(f"{side}_upper_arm", sh, el, 0.029 * H * b, 0.021 * H * b)
        cone(f"{side}_forearm", el, wr, 0.021 * H * b, 0.0155 * H * b)
        hd = _unit(hints.get(f"{side}_hand", wr - el))
        hand = subject.p("hand")
        hb = math.sqrt(b)
        cone(
            f"{side}_hand",
            wr + 0.012 * H * hd,
            wr + (hand - 0.012 * H) * hd,
            0.017 * H * hb,
            0.012 * H * hb,
        )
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
        ell(
            f"{side}_foot",
            an + 0.06 * H * ff - (ah - 0.019 * H) * fu,
            np.stack([fl, ff, fu]),
            (0.027 * H * b**0.3, 0.05 * H, 0.019 * H),
        )  # forefoot, ~0.055 H wide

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
    ``"random"``: :meth:`Subject.random` from ``rng``; ``"stylised"``:
    :meth:`Subject.stylised`, dev bodies), turned by ``yaw_deg`` about +Z.

    Parametric poses stand with the lowest body point on the floor (z = 0), the hip
    midpoint above the origin; mocap frames keep the clip's root position (scaled to
    the subject's leg length, rotated by ``yaw_deg``), lifted when the retargeted body
    would reach below the floor.
    """
    rng = _rng(rng)
    if isinstance(subject, str):
        if subject not in ("random", "stylised"):
            raise ValueError(
                f"subject must be a Subject, None, 'random' or 'stylised', got {subject!r}"
            )
        subject = Subject.random(rng) if subject == "random" else Subject.stylised(rng)
    subject = subject or Subject()
    from hullskel.worker.synthetic.mocap import load_pose  # mocap builds on Pose and Subject

    p = load_pose(pose) if isinstance(pose, str) else pose
    if yaw_deg:
        p = p.rotated(yaw_deg)
    joints, hints = _skeleton(p, subject)
    body = body_from_joints(joints, subject, hints, pose=p.name)
    lowest = body.bounds()[0][2]
    if p.root is None or lowest < 0.0:  # stand on the floor; mocap may not sink through it
        body = body.translated([0.0, 0.0, -lowest])
    return body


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
            v = (
                ells[i, 3 + 3 * k] * dx + ells[i, 4 + 3 * k] * dy + ells[i, 5 + 3 * k] * dz
            ) / ells[i, 12 + k]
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
