"""The body model of the fit: API.md's 15-joint tree fleshed out with capsules.

Kinematic tree (rest pose = the start joints of one labelling hypothesis, bone lengths
fixed inside a frame):

- root: the torso joint, position ``p`` (3) and orientation ``w0`` (3, rotation vector);
  the pelvis block (both hips, ``torso_hip`` from the torso) turns with it;
- spine: the chest block (neck, both shoulders beside it) turns by ``ws`` (3: bend and
  twist) on top of the root;
- neck -> head: 2 swing dof in the chest frame;
- each limb (legs on the pelvis, arms on the chest): the proximal bone swings 2 dof, the
  distal bone 2 dof on top of it (4 per limb; for the joint positions API.md asks for this
  is the same as a 3-dof ball joint plus a hinge, without the twist the capsules cannot see).

27 parameters in all (:data:`N_PARAMS`), 35 with the eight segment lengths free
(:data:`N_PARAMS_FREE`: a relative length change per segment, left and right shared).
:meth:`BodyModel.pose` is batched: ``theta`` is ``(B, 27)`` or ``(B, 35)`` and every output
carries the batch axis, so that a finite-difference Jacobian costs one vectorised call.

Shape: limbs, neck, clavicles, hands and feet are round cones (capsules with two radii),
the trunk is three pairs of capsules standing in for the pelvis, abdomen and chest
ellipsoids, the head a short capsule. Radii are stature fractions (the synthetic
generator's anthropometry, ``hullskel.worker.synthetic.body``) scaled per limb bone and
for the head from the silhouettes' widths along the start pose
(``hullskel.worker.rigid.fit.solve.estimate_radius_scale``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hullskel.worker.joint_set import JOINT_NAMES
from numba import njit

JI = {n: i for i, n in enumerate(JOINT_NAMES)}
#: (name, proximal, middle, distal joint, parent block) of the four limbs, in parameter order.
LIMBS = (
    ("left_leg", "left_hip", "left_knee", "left_ankle", "pelvis"),
    ("right_leg", "right_hip", "right_knee", "right_ankle", "pelvis"),
    ("left_arm", "left_shoulder", "left_elbow", "left_wrist", "chest"),
    ("right_arm", "right_shoulder", "right_elbow", "right_wrist", "chest"),
)
N_PARAMS = 27
SL_T, SL_ROOT, SL_SPINE, SL_HEAD = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 11)
#: Free segment lengths (``fit_body(free_lengths=True)``): eight more parameters after the
#: 27 of the pose, one per segment of ``params.subject.segment_lengths`` in this order
#: (left and right share theirs), each the relative change ``s`` of the model's length
#: (length ``L (1 + s)``, dimensionless). A ``theta`` of :data:`N_PARAMS_FREE` columns
#: carries them; one of :data:`N_PARAMS` columns holds the lengths fixed.
LENGTH_PARAMS = (
    "torso_neck", "neck_head", "torso_hip", "hip_knee", "knee_ankle",
    "neck_shoulder", "shoulder_elbow", "elbow_wrist",
)  # fmt: skip
N_LENGTHS = len(LENGTH_PARAMS)
N_PARAMS_FREE = N_PARAMS + N_LENGTHS
SL_LEN = slice(N_PARAMS, N_PARAMS_FREE)


def limb_slice(k: int) -> slice:
    return slice(11 + 4 * k, 15 + 4 * k)


#: Capsules: name, (radius at a, radius at b) in statures, joints it reports on.
CAPSULES: tuple[tuple[str, tuple[float, float], tuple[str, ...]], ...] = (
    ("pelvis_l", (0.063, 0.063), ("torso", "left_hip")),
    ("pelvis_r", (0.063, 0.063), ("torso", "right_hip")),
    ("abdomen_l", (0.056, 0.056), ("torso",)),
    ("abdomen_r", (0.056, 0.056), ("torso",)),
    ("chest_l", (0.058, 0.058), ("neck",)),
    ("chest_r", (0.058, 0.058), ("neck",)),
    ("neck", (0.033, 0.031), ("neck", "head")),
    ("head", (0.052, 0.052), ("head",)),
    ("clavicle_l", (0.032, 0.030), ("left_shoulder",)),
    ("clavicle_r", (0.032, 0.030), ("right_shoulder",)),
    ("left_thigh", (0.050, 0.031), ("left_hip", "left_knee")),
    ("left_shank", (0.031, 0.019), ("left_knee", "left_ankle")),
    ("left_foot", (0.020, 0.016), ("left_ankle",)),
    ("right_thigh", (0.050, 0.031), ("right_hip", "right_knee")),
    ("right_shank", (0.031, 0.019), ("right_knee", "right_ankle")),
    ("right_foot", (0.020, 0.016), ("right_ankle",)),
    ("left_upper_arm", (0.029, 0.021), ("left_shoulder", "left_elbow")),
    ("left_forearm", (0.021, 0.0155), ("left_elbow", "left_wrist")),
    ("left_hand", (0.016, 0.012), ("left_wrist",)),
    ("right_upper_arm", (0.029, 0.021), ("right_shoulder", "right_elbow")),
    ("right_forearm", (0.021, 0.0155), ("right_elbow", "right_wrist")),
    ("right_hand", (0.016, 0.012), ("right_wrist",)),
)
CAPSULE_INDEX = {c[0]: i for i, c in enumerate(CAPSULES)}
#: The capsules whose radius is scaled from the silhouettes (upper and lower limb bones).
SCALED = (
    "left_thigh", "left_shank", "right_thigh", "right_shank",
    "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm",
)  # fmt: skip


def unit(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    return v / np.maximum(n, 1e-12)


def rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``(..., 3)``."""
    w = np.asarray(w, dtype=np.float64)
    return _rodrigues_kernel(np.ascontiguousarray(w.reshape(-1, 3))).reshape(*w.shape[:-1], 3, 3)


@njit(cache=True)
def _rodrigues_kernel(w):  # pragma: no cover - compiled
    n = w.shape[0]
    out = np.empty((n, 3, 3))
    for i in range(n):
        th = math.sqrt(w[i, 0] * w[i, 0] + w[i, 1] * w[i, 1] + w[i, 2] * w[i, 2])
        d = th if th > 1e-12 else 1.0
        kx, ky, kz = w[i, 0] / d, w[i, 1] / d, w[i, 2] / d
        s, c = math.sin(th), 1.0 - math.cos(th)
        # I + s K + c K K, K the cross-product matrix of k
        out[i, 0, 0] = 1.0 + c * (-ky * ky - kz * kz)
        out[i, 0, 1] = -s * kz + c * (kx * ky)
        out[i, 0, 2] = s * ky + c * (kx * kz)
        out[i, 1, 0] = s * kz + c * (kx * ky)
        out[i, 1, 1] = 1.0 + c * (-kx * kx - kz * kz)
        out[i, 1, 2] = -s * kx + c * (ky * kz)
        out[i, 2, 0] = -s * ky + c * (kx * kz)
        out[i, 2, 1] = s * kx + c * (ky * kz)
        out[i, 2, 2] = 1.0 + c * (-kx * kx - ky * ky)
    return out


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two ``(B, 3)`` arrays (compiled; other shapes: ``np.cross``)."""
    if a.ndim == 2 and a.shape == b.shape and a.shape[1] == 3:
        return _cross_kernel(
            np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
        )
    return np.cross(a, b)


@njit(cache=True)
def _cross_kernel(a, b):  # pragma: no cover - compiled
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i, 0] = a[i, 1] * b[i, 2] - a[i, 2] * b[i, 1]
        out[i, 1] = a[i, 2] * b[i, 0] - a[i, 0] * b[i, 2]
        out[i, 2] = a[i, 0] * b[i, 1] - a[i, 1] * b[i, 0]
    return out


def _perp_basis(d: np.ndarray) -> np.ndarray:
    """(3, 2): two unit vectors perpendicular to unit ``d`` and to each other."""
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = unit(_cross3(d, a))
    return np.stack([e1, _cross3(d, e1)], axis=1)


def _swing(d: np.ndarray, t: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) turning unit ``d`` onto unit ``t`` about an axis
    perpendicular to ``d`` (antiparallel: about ``basis``' first column, ``(3, 2)``)."""
    c = _cross3(d, t)
    s = float(np.linalg.norm(c))
    ang = math.atan2(s, float(d @ t))
    if s < 1e-9:
        return basis[:, 0] * ang  # 0 when parallel, half a turn when antiparallel
    return c / s * ang


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _dir(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.asarray(fallback, dtype=np.float64)


def _orth(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``v`` made perpendicular to unit ``axis`` (batched), normalised."""
    return unit(v - axis * np.sum(v * axis, axis=-1, keepdims=True))


@dataclass
class Pose:
    """Batched posed model: joints ``(B, 15, 3)``, capsule ends ``a``, ``b`` ``(B, K, 3)``,
    the pelvis frame (``left_p``, ``fwd_p``, ``up_p``), chest ``up_c`` and every bone's
    unit direction (``dirs``: limb name -> (upper, lower), ``head``), all ``(B, 3)``."""

    joints: np.ndarray
    a: np.ndarray
    b: np.ndarray
    left_p: np.ndarray
    fwd_p: np.ndarray
    up_p: np.ndarray
    up_c: np.ndarray
    twist: np.ndarray
    dirs: dict[str, tuple[np.ndarray, np.ndarray]]


class BodyModel:
    """Rest pose from 15 start joints, bone lengths and radii; :meth:`pose` maps
    parameters to joints and capsules.

    ``lengths``: the eight segment lengths of ``params.subject.segment_lengths``
    (``hullskel.worker.rigid.joints.SEGMENT_NAMES``, world units): held by a ``theta`` of
    :data:`N_PARAMS` columns, scaled by ``1 + s`` (:data:`LENGTH_PARAMS`) by one of
    :data:`N_PARAMS_FREE`; ``height`` scales the shape (radii, trunk, hands and feet).
    """

    def __init__(
        self,
        start: dict[str, np.ndarray],
        lengths: dict[str, float],
        height: float,
        up: np.ndarray,
        radius_scale: np.ndarray | None = None,
    ):
        J0 = {n: np.asarray(start[n], dtype=np.float64) for n in JOINT_NAMES}
        self.start = J0
        self.height = H = float(height)
        self.up = up = unit(np.asarray(up, dtype=np.float64))
        self.lengths = dict(lengths)
        L = self.lengths
        self.torso0 = J0["torso"]
        lat = _dir(
            J0["left_hip"] - J0["right_hip"],
            _dir(J0["left_shoulder"] - J0["right_shoulder"], [1, 0, 0]),
        )
        self.hip_off = {
            s: L["torso_hip"] * _dir(J0[f"{s}_hip"] - J0["torso"], -up + sg * 0.6 * lat)
            for s, sg in (("left", 1.0), ("right", -1.0))
        }
        self.neck_off = L["torso_neck"] * _dir(J0["neck"] - J0["torso"], up)
        self.sh_off = {
            s: L["neck_shoulder"] * _dir(J0[f"{s}_shoulder"] - J0["neck"], sg * lat)
            for s, sg in (("left", 1.0), ("right", -1.0))
        }
        self.head_dir0 = _dir(J0["head"] - J0["neck"], up)
        self.head_basis = _perp_basis(self.head_dir0)
        self.up_p0 = unit(self.neck_off)
        self.limb_rest = []
        for _name, j1, j2, j3, _parent in LIMBS:
            arm = "shoulder" in j1
            fall = -up
            d1 = _dir(J0[j2] - J0[j1], fall)
            d2 = _dir(J0[j3] - J0[j2], d1)
            l1 = L["shoulder_elbow"] if arm else L["hip_knee"]
            l2 = L["elbow_wrist"] if arm else L["knee_ankle"]
            self.limb_rest.append((d1, _perp_basis(d1), l1, d2, _perp_basis(d2), l2))
        r = np.array([c[1] for c in CAPSULES], dtype=np.float64) * H
        if radius_scale is not None:
            r = r * np.asarray(radius_scale, dtype=np.float64)[:, None]
        self.radii = r  # (K, 2)
        # the rest pose packed for the compiled kinematics (_pose_kernel)
        self._c_vec = np.stack(
            [self.torso0, self.hip_off["left"], self.hip_off["right"], self.neck_off,
             self.sh_off["left"], self.sh_off["right"], self.head_dir0, self.up]
        )  # fmt: skip
        self._c_basis = np.stack(
            [self.head_basis] + [lr[i] for lr in self.limb_rest for i in (1, 4)]
        )
        self._c_dirs = np.stack([lr[i] for lr in self.limb_rest for i in (0, 3)])
        self._c_len = np.array(
            [lr[i] for lr in self.limb_rest for i in (2, 5)] + [L["neck_head"], H], dtype=np.float64
        )

    # ------------------------------------------------------------------ kinematics
    def pose(self, theta: np.ndarray) -> Pose:
        """The posed model of parameter vectors ``theta`` ``(B, 27)`` or, with free
        lengths, ``(B, 35)`` (compiled: :func:`_pose_kernel`; :meth:`pose_numpy` is its
        NumPy twin)."""
        th = np.ascontiguousarray(np.atleast_2d(np.asarray(theta, dtype=np.float64)))
        if th.shape[1] not in (N_PARAMS, N_PARAMS_FREE):
            raise ValueError(f"theta has {th.shape[1]} columns, not {N_PARAMS} or {N_PARAMS_FREE}")
        J, a, b, frames, twist, dirs = _pose_kernel(
            th, self._c_vec, self._c_basis, self._c_dirs, self._c_len
        )
        d = {name: (dirs[:, 2 * k], dirs[:, 2 * k + 1]) for k, (name, *_) in enumerate(LIMBS)}
        d["head"] = (dirs[:, 8], dirs[:, 8])
        return Pose(J, a, b, frames[:, 0], frames[:, 1], frames[:, 2], frames[:, 3], twist, d)

    def pose_numpy(self, theta: np.ndarray) -> Pose:
        th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        B = th.shape[0]
        H = self.height
        f = length_factors(th)  # (B, 8) length over the model's, by LENGTH_PARAMS
        fi = {name: f[:, i : i + 1] for i, name in enumerate(LENGTH_PARAMS)}
        p = self.torso0 + th[:, SL_T] * (H / 1000.0)
        R0 = rodrigues(th[:, SL_ROOT])
        Rc = R0 @ rodrigues(th[:, SL_SPINE])
        J = np.empty((B, 15, 3))
        J[:, JI["torso"]] = p
        for s in ("left", "right"):
            J[:, JI[f"{s}_hip"]] = p + fi["torso_hip"] * (R0 @ self.hip_off[s])
        neck = p + fi["torso_neck"] * (Rc @ self.neck_off)
        J[:, JI["neck"]] = neck
        for s in ("left", "right"):
            J[:, JI[f"{s}_shoulder"]] = neck + fi["neck_shoulder"] * (Rc @ self.sh_off[s])
        Gh = Rc @ rodrigues(th[:, SL_HEAD] @ self.head_basis.T)
        d_head = Gh @ self.head_dir0
        J[:, JI["head"]] = neck + self.lengths["neck_head"] * fi["neck_head"] * d_head
        dirs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for k, (name, j1, j2, j3, parent) in enumerate(LIMBS):
            d1, b1, l1, d2, b2, l2 = self.limb_rest[k]
            arm = parent == "chest"
            f1 = fi["shoulder_elbow" if arm else "hip_knee"]
            f2 = fi["elbow_wrist" if arm else "knee_ankle"]
            q = th[:, limb_slice(k)]
            G1 = (R0 if parent == "pelvis" else Rc) @ rodrigues(q[:, 0:2] @ b1.T)
            u1 = G1 @ d1
            G2 = G1 @ rodrigues(q[:, 2:4] @ b2.T)
            u2 = G2 @ d2
            J[:, JI[j2]] = J[:, JI[j1]] + l1 * f1 * u1
            J[:, JI[j3]] = J[:, JI[j2]] + l2 * f2 * u2
            dirs[name] = (u1, u2)
        hip_mid = 0.5 * (J[:, JI["left_hip"]] + J[:, JI["right_hip"]])
        up_p = unit(p - hip_mid + 1e-9 * self.up)
        left_p = _orth(J[:, JI["left_hip"]] - J[:, JI["right_hip"]], up_p)
        fwd_p = cross(left_p, up_p)
        up_c = unit(neck - p)
        left_c = _orth(J[:, JI["left_shoulder"]] - J[:, JI["right_shoulder"]], up_c)
        fwd_c = cross(left_c, up_c)
        dirs["head"] = (d_head, d_head)
        # the spine's twist: the chest's forward against the pelvis's, about the spine
        fp = _orth(fwd_p, up_c)
        twist = np.arctan2(np.sum(cross(fp, fwd_c) * up_c, axis=-1), np.sum(fp * fwd_c, axis=-1))
        a, b = self._capsules(J, hip_mid, up_p, left_p, fwd_p, up_c, left_c, d_head, dirs)
        return Pose(J, a, b, left_p, fwd_p, up_p, up_c, twist, dirs)

    def _capsules(self, J, hip_mid, up_p, left_p, fwd_p, up_c, left_c, d_head, dirs):
        H = self.height
        B = J.shape[0]
        K = len(CAPSULES)
        a = np.empty((B, K, 3))
        b = np.empty((B, K, 3))
        torso, neck, head = J[:, JI["torso"]], J[:, JI["neck"]], J[:, JI["head"]]

        def put(name, pa, pb):
            i = CAPSULE_INDEX[name]
            a[:, i], b[:, i] = pa, pb

        pc = hip_mid + 0.012 * H * up_p
        chest_base = torso + 0.386 * (neck - torso)
        ac = 0.5 * (torso + chest_base)
        cc = neck - 0.10 * H * up_c
        for s, sg in (("l", 1.0), ("r", -1.0)):
            c = pc + sg * 0.035 * H * left_p
            put(f"pelvis_{s}", c - 0.01 * H * up_p, c + 0.01 * H * up_p)
            c = ac + sg * 0.028 * H * left_c
            put(f"abdomen_{s}", c - 0.03 * H * up_c, c + 0.03 * H * up_c)
            c = cc + sg * 0.04 * H * left_c
            put(f"chest_{s}", c - 0.055 * H * up_c, c + 0.055 * H * up_c)
            side = "left" if s == "l" else "right"
            put(
                f"clavicle_{s}",
                neck - 0.015 * H * up_c + sg * 0.02 * H * left_c,
                J[:, JI[f"{side}_shoulder"]],
            )
        put("neck", neck - 0.03 * H * up_c, head - 0.035 * H * d_head)
        put("head", head - 0.012 * H * d_head, head + 0.012 * H * d_head)
        for name, j1, j2, j3, _parent in LIMBS:
            side = name.split("_")[0]
            u1, u2 = dirs[name]
            p1, p2, p3 = J[:, JI[j1]], J[:, JI[j2]], J[:, JI[j3]]
            if name.endswith("leg"):
                put(f"{side}_thigh", p1, p2)
                put(f"{side}_shank", p2, p3)
                s0 = p3 + 0.025 * H * u2
                put(f"{side}_foot", s0, s0 + 0.09 * H * _orth(fwd_p, u2))
            else:
                put(f"{side}_upper_arm", p1, p2)
                put(f"{side}_forearm", p2, p3)
                put(f"{side}_hand", p3 + 0.012 * H * u2, p3 + 0.09 * H * u2)
        return a, b

    def limb_params_for(
        self, theta: np.ndarray, k: int, t1: np.ndarray, t2: np.ndarray
    ) -> np.ndarray:
        """Limb ``k``'s four parameters (:func:`limb_slice`) that point its upper and
        lower bone along the world unit directions ``t1`` and ``t2`` when the rest of the
        body is posed by ``theta``: each bone's swing is the shortest rotation of its rest
        direction onto the target in its parent's frame (an axis perpendicular to the
        rest direction, so its two swing coordinates hold it exactly)."""
        th = np.asarray(theta, dtype=np.float64)
        R0 = rodrigues(th[SL_ROOT])
        parent = R0 if LIMBS[k][4] == "pelvis" else R0 @ rodrigues(th[SL_SPINE])
        d1, b1, _l1, d2, b2, _l2 = self.limb_rest[k]
        w1 = _swing(d1, parent.T @ unit(np.asarray(t1, dtype=np.float64)), b1)
        G1 = parent @ rodrigues(w1)
        w2 = _swing(d2, G1.T @ unit(np.asarray(t2, dtype=np.float64)), b2)
        return np.r_[b1.T @ w1, b2.T @ w2]

    def joints_dict(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        J = self.pose(np.asarray(theta)[None]).joints[0]
        return {n: J[i].copy() for i, n in enumerate(JOINT_NAMES)}

    def lengths_at(self, theta: np.ndarray) -> dict[str, float]:
        """The eight segment lengths (world units) of parameter vector ``theta`` (the
        model's own when ``theta`` holds the lengths fixed)."""
        f = length_factors(np.asarray(theta, dtype=np.float64)[None])[0]
        return {n: float(self.lengths[n] * f[i]) for i, n in enumerate(LENGTH_PARAMS)}


def length_factors(theta: np.ndarray) -> np.ndarray:
    """``(B, 8)`` segment lengths over the model's (:data:`LENGTH_PARAMS` order) of
    parameter vectors ``(B, P)``: ``1 + s`` with free lengths, ones without."""
    if theta.shape[1] == N_PARAMS_FREE:
        return 1.0 + theta[:, SL_LEN]
    if theta.shape[1] != N_PARAMS:
        raise ValueError(f"theta has {theta.shape[1]} columns, not {N_PARAMS} or {N_PARAMS_FREE}")
    return np.ones((theta.shape[0], N_LENGTHS))


# Joint and capsule indices the compiled kinematics is written against.
assert JOINT_NAMES == (
    "torso", "neck", "head", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee",
    "right_ankle", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow",
    "right_wrist",
)  # fmt: skip
assert [c[0] for c in CAPSULES[:10]] == [
    "pelvis_l", "pelvis_r", "abdomen_l", "abdomen_r", "chest_l", "chest_r", "neck", "head",
    "clavicle_l", "clavicle_r",
]  # fmt: skip
assert [c[0] for c in CAPSULES[10:]] == [
    f"{s}_{b}" for s in ("left", "right") for b in ("thigh", "shank", "foot")
] + [f"{s}_{b}" for s in ("left", "right") for b in ("upper_arm", "forearm", "hand")]
#: (proximal, middle, distal joint index, parent: 0 pelvis, 1 chest) per limb, LIMBS order.
_LIMB_IDX = np.array(
    [(JI[j1], JI[j2], JI[j3], 0 if par == "pelvis" else 1) for _n, j1, j2, j3, par in LIMBS]
)


@njit(cache=True)
def _rot1(wx, wy, wz, out):  # pragma: no cover - compiled
    th = math.sqrt(wx * wx + wy * wy + wz * wz)
    d = th if th > 1e-12 else 1.0
    kx, ky, kz = wx / d, wy / d, wz / d
    s, c = math.sin(th), 1.0 - math.cos(th)
    out[0, 0] = 1.0 + c * (-ky * ky - kz * kz)
    out[0, 1] = -s * kz + c * (kx * ky)
    out[0, 2] = s * ky + c * (kx * kz)
    out[1, 0] = s * kz + c * (kx * ky)
    out[1, 1] = 1.0 + c * (-kx * kx - kz * kz)
    out[1, 2] = -s * kx + c * (ky * kz)
    out[2, 0] = -s * ky + c * (kx * kz)
    out[2, 1] = s * kx + c * (ky * kz)
    out[2, 2] = 1.0 + c * (-kx * kx - ky * ky)


@njit(cache=True)
def _mm(A, B, out):  # pragma: no cover - compiled
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _mv(A, v, out):  # pragma: no cover - compiled
    for i in range(3):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]


@njit(cache=True)
def _unit1(v, out):  # pragma: no cover - compiled
    n = max(math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), 1e-12)
    out[0], out[1], out[2] = v[0] / n, v[1] / n, v[2] / n


@njit(cache=True)
def _orth1(v, ax, out):  # pragma: no cover - compiled
    d = v[0] * ax[0] + v[1] * ax[1] + v[2] * ax[2]
    tmp = np.empty(3)
    for i in range(3):
        tmp[i] = v[i] - ax[i] * d
    _unit1(tmp, out)


@njit(cache=True)
def _cross1(a, b, out):  # pragma: no cover - compiled
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _pose_kernel(th, cvec, cbasis, cdirs, clen):  # pragma: no cover - compiled
    """:meth:`BodyModel.pose_numpy`, compiled: joints (B, 15, 3), capsule ends a, b
    (B, 22, 3), frames (B, 4, 3: left_p, fwd_p, up_p, up_c), twist (B,), bone directions
    (B, 9, 3: per limb upper, lower; then the head)."""
    nb = th.shape[0]
    H = clen[9]
    torso0, hip_l, hip_r, neck_off = cvec[0], cvec[1], cvec[2], cvec[3]
    sh_l, sh_r, head_dir0, up = cvec[4], cvec[5], cvec[6], cvec[7]
    J = np.empty((nb, 15, 3))
    A = np.empty((nb, 22, 3))
    Bc = np.empty((nb, 22, 3))
    frames = np.empty((nb, 4, 3))
    twist = np.empty(nb)
    dirs = np.empty((nb, 9, 3))
    R0 = np.empty((3, 3))
    Rs = np.empty((3, 3))
    Rc = np.empty((3, 3))
    Rl = np.empty((3, 3))
    G1 = np.empty((3, 3))
    G2 = np.empty((3, 3))
    v = np.empty(3)
    w = np.empty(3)
    p = np.empty(3)
    neck = np.empty(3)
    head = np.empty(3)
    d_head = np.empty(3)
    up_p = np.empty(3)
    left_p = np.empty(3)
    fwd_p = np.empty(3)
    up_c = np.empty(3)
    left_c = np.empty(3)
    fwd_c = np.empty(3)
    fp = np.empty(3)
    hip_mid = np.empty(3)
    fl = np.ones(8)  # length factors, LENGTH_PARAMS order
    free = th.shape[1] > 27
    for b in range(nb):
        t = th[b]
        if free:
            for i in range(8):
                fl[i] = 1.0 + t[27 + i]
        for i in range(3):
            p[i] = torso0[i] + t[i] * (H / 1000.0)
        _rot1(t[3], t[4], t[5], R0)
        _rot1(t[6], t[7], t[8], Rs)
        _mm(R0, Rs, Rc)
        for i in range(3):
            J[b, 0, i] = p[i]
        _mv(R0, hip_l, v)
        for i in range(3):
            J[b, 3, i] = p[i] + fl[2] * v[i]
        _mv(R0, hip_r, v)
        for i in range(3):
            J[b, 6, i] = p[i] + fl[2] * v[i]
        _mv(Rc, neck_off, v)
        for i in range(3):
            neck[i] = p[i] + fl[0] * v[i]
            J[b, 1, i] = neck[i]
        _mv(Rc, sh_l, v)
        for i in range(3):
            J[b, 9, i] = neck[i] + fl[5] * v[i]
        _mv(Rc, sh_r, v)
        for i in range(3):
            J[b, 12, i] = neck[i] + fl[5] * v[i]
        hb = cbasis[0]
        for i in range(3):
            w[i] = hb[i, 0] * t[9] + hb[i, 1] * t[10]
        _rot1(w[0], w[1], w[2], Rl)
        _mm(Rc, Rl, G1)
        _mv(G1, head_dir0, d_head)
        for i in range(3):
            head[i] = neck[i] + clen[8] * fl[1] * d_head[i]
            J[b, 2, i] = head[i]
            dirs[b, 8, i] = d_head[i]
        for k in range(4):
            j1, j2, j3, par = _LIMB_IDX[k, 0], _LIMB_IDX[k, 1], _LIMB_IDX[k, 2], _LIMB_IDX[k, 3]
            q0 = 11 + 4 * k
            b1, b2 = cbasis[1 + 2 * k], cbasis[2 + 2 * k]
            for i in range(3):
                w[i] = b1[i, 0] * t[q0] + b1[i, 1] * t[q0 + 1]
            _rot1(w[0], w[1], w[2], Rl)
            if par == 0:
                _mm(R0, Rl, G1)
            else:
                _mm(Rc, Rl, G1)
            # legs: hip_knee, knee_ankle (3, 4); arms: shoulder_elbow, elbow_wrist (6, 7)
            f1 = fl[3] if k < 2 else fl[6]
            f2 = fl[4] if k < 2 else fl[7]
            _mv(G1, cdirs[2 * k], v)
            for i in range(3):
                dirs[b, 2 * k, i] = v[i]
                J[b, j2, i] = J[b, j1, i] + clen[2 * k] * f1 * v[i]
            for i in range(3):
                w[i] = b2[i, 0] * t[q0 + 2] + b2[i, 1] * t[q0 + 3]
            _rot1(w[0], w[1], w[2], Rl)
            _mm(G1, Rl, G2)
            _mv(G2, cdirs[2 * k + 1], v)
            for i in range(3):
                dirs[b, 2 * k + 1, i] = v[i]
                J[b, j3, i] = J[b, j2, i] + clen[2 * k + 1] * f2 * v[i]
        for i in range(3):
            hip_mid[i] = 0.5 * (J[b, 3, i] + J[b, 6, i])
            v[i] = p[i] - hip_mid[i] + 1e-9 * up[i]
        _unit1(v, up_p)
        for i in range(3):
            v[i] = J[b, 3, i] - J[b, 6, i]
        _orth1(v, up_p, left_p)
        _cross1(left_p, up_p, fwd_p)
        for i in range(3):
            v[i] = neck[i] - p[i]
        _unit1(v, up_c)
        for i in range(3):
            v[i] = J[b, 9, i] - J[b, 12, i]
        _orth1(v, up_c, left_c)
        _cross1(left_c, up_c, fwd_c)
        _orth1(fwd_p, up_c, fp)
        _cross1(fp, fwd_c, v)
        twist[b] = math.atan2(
            v[0] * up_c[0] + v[1] * up_c[1] + v[2] * up_c[2],
            fp[0] * fwd_c[0] + fp[1] * fwd_c[1] + fp[2] * fwd_c[2],
        )
        for i in range(3):
            frames[b, 0, i] = left_p[i]
            frames[b, 1, i] = fwd_p[i]
            frames[b, 2, i] = up_p[i]
            frames[b, 3, i] = up_c[i]
        # capsules (BodyModel._capsules)
        for i in range(3):
            torso = J[b, 0, i]
            pc = hip_mid[i] + 0.012 * H * up_p[i]
            chest_base = torso + 0.386 * (neck[i] - torso)
            ac = 0.5 * (torso + chest_base)
            cc = neck[i] - 0.10 * H * up_c[i]
            for si in range(2):
                sg = 1.0 if si == 0 else -1.0
                c = pc + sg * 0.035 * H * left_p[i]
                A[b, 0 + si, i] = c - 0.01 * H * up_p[i]
                Bc[b, 0 + si, i] = c + 0.01 * H * up_p[i]
                c = ac + sg * 0.028 * H * left_c[i]
                A[b, 2 + si, i] = c - 0.03 * H * up_c[i]
                Bc[b, 2 + si, i] = c + 0.03 * H * up_c[i]
                c = cc + sg * 0.04 * H * left_c[i]
                A[b, 4 + si, i] = c - 0.055 * H * up_c[i]
                Bc[b, 4 + si, i] = c + 0.055 * H * up_c[i]
                A[b, 8 + si, i] = neck[i] - 0.015 * H * up_c[i] + sg * 0.02 * H * left_c[i]
                Bc[b, 8 + si, i] = J[b, 9 if si == 0 else 12, i]
            A[b, 6, i] = neck[i] - 0.03 * H * up_c[i]
            Bc[b, 6, i] = head[i] - 0.035 * H * d_head[i]
            A[b, 7, i] = head[i] - 0.012 * H * d_head[i]
            Bc[b, 7, i] = head[i] + 0.012 * H * d_head[i]
        for k in range(4):
            j1, j2, j3 = _LIMB_IDX[k, 0], _LIMB_IDX[k, 1], _LIMB_IDX[k, 2]
            c0 = 10 + 3 * k  # thigh/shank/foot, upper arm/forearm/hand
            u2 = dirs[b, 2 * k + 1]
            if k < 2:
                _orth1(fwd_p, u2, v)
            for i in range(3):
                A[b, c0, i] = J[b, j1, i]
                Bc[b, c0, i] = J[b, j2, i]
                A[b, c0 + 1, i] = J[b, j2, i]
                Bc[b, c0 + 1, i] = J[b, j3, i]
                if k < 2:
                    s0 = J[b, j3, i] + 0.025 * H * u2[i]
                    A[b, c0 + 2, i] = s0
                    Bc[b, c0 + 2, i] = s0 + 0.09 * H * v[i]
                else:
                    A[b, c0 + 2, i] = J[b, j3, i] + 0.012 * H * u2[i]
                    Bc[b, c0 + 2, i] = J[b, j3, i] + 0.09 * H * u2[i]
    return J, A, Bc, frames, twist, dirs
