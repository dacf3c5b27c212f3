"""2-D keypoints in the fit's energy: a robust reprojection term, weighted by confidence.

When the frames come as raw video, the landmark model that segments the person
(``hullskel.worker.takes.segmentation``, BlazePose) also gives 33 2-D landmarks per camera.
The silhouettes give shape and extent; the keypoints tell left from right and an arm from
the head, which the silhouettes cannot (a body and its mirror have the same outline).

Input (``params.keypoints``, checked by ``hullskel.worker.params.parse_params``): per
camera, named joints of ``JOINT_NAMES`` -> ``[x, y, confidence]``, x and y in the camera's
full-resolution pixels (OpenCV's convention: pixel centres at integers), confidence in 0..1
(0: ignored).
:func:`from_blazepose` makes that from BlazePose's 33 landmarks.

Residuals, per keypoint ``i`` (camera ``c``, joint ``j``): ``d = pi_c(X_j) - k_i`` (full-res
px), robustified by the Cauchy loss at :data:`SCALE_PX` (it redescends: a keypoint the
landmark model put on the wrong limb, or swapped left/right in one view, pulls little) and
weighted ``w_i = W_KP * confidence``: the two residuals ``sqrt(w_i) s(e) d``, ``e = |d|``,
``s(e) = sqrt(2 rho(e)) / e``, so that their half square is ``w_i rho(e)`` and the solver's
plain least squares on them is the robust cost (they join the priors' rows, unit weight). Their
Jacobian is analytic through the projection (``jacobian._project_grad``) from the joints'
derivatives in the parameters that ``jacobian._linearise`` already has.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from hullskel.worker.joint_set import JOINT_NAMES
from hullskel.worker.rigid.fit.energy import _project1
from hullskel.worker.rigid.fit.jacobian import _project_grad
from numba import njit

#: Cauchy scale, full-resolution px: a keypoint within about this of the projected joint
#: pulls as a square, one farther out less and less (a landmark model's joint is a few cm
#: off the joint centre, 10-20 px at 1920 rows, and sometimes on the wrong limb). 5 and 20
#: px did about as well on the dev frames (``bench/keypoints_synthetic.py``).
SCALE_PX = 10.0
#: Weight of a keypoint at confidence 1, against the image residuals' unit weight (a view
#: has ~370 of those, each Huber at 3 px; a frame has ~12 keypoints a view). On the dev
#: split's generator frames (``bench/keypoints_synthetic.py``) with keypoints on the joints
#: (3 px noise) more is better (MPJPE 17.9 / 16.1 / 15.3 / 13.4 mm at 1 / 2 / 4 / 8, 24-26 mm
#: alone in the same runs); with keypoints of points 40 mm off each joint (a landmark
#: model's own joint definition) the clean frames got worse, from 9.5 mm alone to 12.1 at 2,
#: 15.8 at 4 and 21.2 at 8: 2 keeps most of the gain and the silhouettes' say over where a
#: joint centre is.
W_KP = 2.0

#: BlazePose landmark indices (MediaPipe's pose topology; its left is the subject's left,
#: as ours) of the joints the keypoints stand for, with a weight per joint (times the
#: landmark's confidence). Shoulders, elbows, wrists, knees and ankles are labelled near the
#: joint centres in BlazePose's training data, near enough ours. Its hips are not the hip
#: centres (markerless and marker-based hips disagree by 20-50 mm, ANTHROPOMETRY.md; the
#: centres lie deep in the pelvis, 0.09-0.10 H apart): a modest weight, they tell left from
#: right more than where the femoral heads are. The head centre is taken between the two
#: ears (the ear canals sit a few cm below it, and one ear is often hidden: a low weight,
#: the lower confidence of the two). The neck and the torso have no landmark: the neck's
#: base level with the shoulders is already held by the shoulders (the chest block carries
#: both), and nothing marks the navel-height torso point.
BLAZEPOSE_JOINTS: dict[str, tuple[tuple[int, ...], float]] = {
    "left_shoulder": ((11,), 1.0),
    "right_shoulder": ((12,), 1.0),
    "left_elbow": ((13,), 1.0),
    "right_elbow": ((14,), 1.0),
    "left_wrist": ((15,), 1.0),
    "right_wrist": ((16,), 1.0),
    "left_hip": ((23,), 0.3),
    "right_hip": ((24,), 0.3),
    "left_knee": ((25,), 1.0),
    "right_knee": ((26,), 1.0),
    "left_ankle": ((27,), 1.0),
    "right_ankle": ((28,), 1.0),
    "head": ((7, 8), 0.3),
}
N_BLAZEPOSE = 33

JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}


@dataclass
class Keypoints:
    """One frame's keypoints packed for the kernels (``M`` of them, every camera).

    ``K`` ``(C, 3, 3)``, ``dist`` ``(C, 8)``, ``R`` ``(C, 3, 3)``, ``t`` ``(C, 3)``: the cameras;
    ``cam`` ``(M,)``, ``joint`` ``(M,)`` indices (rig camera order, ``JOINT_NAMES``); ``xy``
    ``(M, 2)`` full-res px; ``weight`` ``(M,)`` = ``W_KP`` x confidence x the caller's weights.
    """

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    cam: np.ndarray
    joint: np.ndarray
    xy: np.ndarray
    weight: np.ndarray
    scale_px: float = SCALE_PX

    def __len__(self) -> int:
        return len(self.cam)

    def residuals(self, joints: np.ndarray) -> np.ndarray:
        """``(B, 2 M)`` robustified residuals of posed joints ``(B, 15, 3)`` (world)."""
        return _residuals_kernel(
            np.ascontiguousarray(joints, dtype=np.float64), self.K, self.dist, self.R, self.t,
            self.cam, self.joint, self.xy, self.weight, float(self.scale_px),
        )  # fmt: skip

    def cost(self, joints: np.ndarray) -> np.ndarray:
        """``(B,)`` the term's cost, ``sum_i w_i rho(e_i)`` (the half square of its residuals)."""
        r = self.residuals(joints)
        return 0.5 * np.sum(r * r, axis=1)

    def linearise(
        self,
        J0: np.ndarray,
        dJ: np.ndarray,
        H: np.ndarray | None = None,
        g: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(residuals ``(2 M,)``, Jacobian ``(2 M, P)``) at joints ``J0`` ``(15, 3)`` with their
        derivatives ``dJ`` ``(P, 15, 3)`` in the ``P`` parameters: analytic through the
        projection and the robust loss. With ``H`` ``(P, P)`` and ``g`` ``(P,)``, the rows go
        into the normal equations instead (``H += j j^T`` on its upper triangle, ``g += j r``,
        unit weight, over the parameters each joint moves with) and the Jacobian comes back
        ``(0, P)``."""
        fused = H is not None
        if not fused:
            H, g = np.zeros((1, 1)), np.zeros(1)
        return _linearise_kernel(
            np.ascontiguousarray(J0, dtype=np.float64), np.ascontiguousarray(dJ, np.float64),
            self.K, self.dist, self.R, self.t, self.cam, self.joint, self.xy, self.weight,
            float(self.scale_px), fused, H, g,
        )  # fmt: skip


def make_keypoints(
    rig,
    keypoints: dict[str, dict[str, Any]] | None,
    weight: float | None = None,
    scale_px: float | None = None,
) -> Keypoints | None:
    """Pack ``params.keypoints`` (camera -> joint -> ``[x, y, confidence]``, as
    ``hullskel.worker.params`` checks them) for the fit; cameras not in the rig and zero
    confidences are left out. None when nothing is left. ``weight``, ``scale_px``: None
    for :data:`W_KP`, :data:`SCALE_PX` (read at the call, so a bench can vary them)."""
    if not keypoints:
        return None
    weight = W_KP if weight is None else float(weight)
    cams = [c for c in rig.cameras if c.name in keypoints]
    rows = []
    for ic, c in enumerate(cams):
        for name, v in keypoints[c.name].items():
            x, y, conf = (float(a) for a in v)
            if conf > 0.0 and name in JOINT_INDEX:
                rows.append((ic, JOINT_INDEX[name], x, y, weight * conf))
    if not rows:
        return None
    a = np.array(rows, dtype=np.float64)

    def dist8(d) -> np.ndarray:
        out = np.zeros(8)
        d = np.asarray(d, dtype=np.float64).ravel()[:8]
        out[: len(d)] = d
        return out

    return Keypoints(
        K=np.stack([np.asarray(c.K, np.float64) for c in cams]),
        dist=np.stack([dist8(c.dist) for c in cams]),
        R=np.stack([np.asarray(c.R, np.float64) for c in cams]),
        t=np.stack([np.asarray(c.t, np.float64).reshape(3) for c in cams]),
        cam=a[:, 0].astype(np.int64),
        joint=a[:, 1].astype(np.int64),
        xy=np.ascontiguousarray(a[:, 2:4]),
        weight=np.ascontiguousarray(a[:, 4]),
        scale_px=SCALE_PX if scale_px is None else float(scale_px),
    )


def from_blazepose(landmarks: np.ndarray | None) -> dict[str, list[float]]:
    """One camera's BlazePose landmarks ``(33, >= 4)`` (x, y frame px with (0, 0) the top-left
    corner of the image, as ``Segmentation.landmarks``; z; visibility; presence, when
    given) -> ``params.keypoints``' joints of that camera (:data:`BLAZEPOSE_JOINTS`):
    ``[x, y, confidence]`` in OpenCV's pixel convention, confidence = visibility x presence x
    the joint's weight. ``{}`` for no landmarks."""
    if landmarks is None:
        return {}
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.ndim != 2 or lm.shape[0] != N_BLAZEPOSE or lm.shape[1] < 4:
        raise ValueError(f"BlazePose landmarks are (33, 4 or 5), got {lm.shape}")
    out = {}
    for name, (idx, w) in BLAZEPOSE_JOINTS.items():
        pts = lm[list(idx)]
        conf = pts[:, 3] * (pts[:, 4] if lm.shape[1] > 4 else 1.0)
        c = float(np.min(conf)) * w
        # MediaPipe's pixels run from the image's corner; OpenCV's (the rig's) from the
        # first pixel's centre: half a pixel apart
        x, y = pts[:, :2].mean(axis=0) - 0.5
        if np.isfinite(x) and np.isfinite(y) and c > 0.0:
            out[name] = [round(float(x), 2), round(float(y), 2), round(float(np.clip(c, 0, 1)), 4)]
    return out


# --------------------------------------------------------------------------- kernels


@njit(cache=True)
def _robust(e, c):  # pragma: no cover - compiled
    """(s(e), s'(e)) of the Cauchy loss at scale ``c``: ``s = sqrt(2 rho(e)) / e``,
    ``rho(e) = c^2 / 2 log(1 + e^2 / c^2)``; 1 and 0 at e -> 0."""
    if e < 1e-6 * c:
        return 1.0, 0.0
    a = e * e / (c * c)
    q = c * math.sqrt(math.log1p(a))  # e s(e)
    dq = e / ((1.0 + a) * q)
    return q / e, (dq * e - q) / (e * e)


@njit(cache=True)
def _residuals_kernel(J, K, dist, R, t, cam, joint, xy, weight, c):  # pragma: no cover
    B = J.shape[0]
    M = cam.shape[0]
    out = np.empty((B, 2 * M))
    for b in range(B):
        for i in range(M):
            v = cam[i]
            X = J[b, joint[i]]
            u, w, _z = _project1(K[v], dist[v], R[v], t[v], 1.0, X[0], X[1], X[2])
            dx, dy = u - xy[i, 0], w - xy[i, 1]
            s, _ = _robust(math.sqrt(dx * dx + dy * dy), c)
            sw = math.sqrt(weight[i]) * s
            out[b, 2 * i] = sw * dx
            out[b, 2 * i + 1] = sw * dy
    return out


@njit(cache=True)
def _linearise_kernel(
    J0, dJ, K, dist, R, t, cam, joint, xy, weight, c, fused, H, g
):  # pragma: no cover - compiled
    """Each keypoint's two rows are ``A dJ[:, j]``, ``A`` ``(2, 3)`` the robustified
    residuals' derivative in the joint's world position (the projection's gradient from
    ``_project_grad`` against the point itself): fused, the rows are summed per joint in
    its 3 coordinates (``A^T A``, ``A^T r``) and each joint's sum goes into ``H``, ``g``
    once, over the parameters it moves with (a joint has a keypoint in most views)."""
    P = dJ.shape[0]
    M = cam.shape[0]
    NJ = J0.shape[0]
    r = np.empty(2 * M)
    Jac = np.zeros((0 if fused else 2 * M, P))
    # per joint: the parameters it moves with (ascending), its derivatives in them
    acts = np.empty((NJ, P), np.int64)
    nact = np.zeros(NJ, np.int64)
    for j in range(NJ):
        for p in range(P):
            if dJ[p, j, 0] != 0.0 or dJ[p, j, 1] != 0.0 or dJ[p, j, 2] != 0.0:
                acts[j, nact[j]] = p
                nact[j] += 1
    eye = np.eye(3)
    xyz = np.arange(3)
    M3 = np.zeros((NJ, 3, 3))  # fused: sum of A^T A per joint
    b3 = np.zeros((NJ, 3))  # fused: sum of A^T r per joint
    used = np.zeros(NJ, np.bool_)
    ax = np.empty(3)  # the keypoint's two rows in the joint's coordinates
    ay = np.empty(3)
    for i in range(M):
        j = joint[i]
        v = cam[i]
        u, w, _z, gr = _project_grad(K[v], dist[v], R[v], t[v], 1.0, J0[j], eye, xyz, 3)
        dx, dy = u - xy[i, 0], w - xy[i, 1]
        e = math.sqrt(dx * dx + dy * dy)
        s, ds = _robust(e, c)
        sw = math.sqrt(weight[i])
        rx, ry = sw * s * dx, sw * s * dy
        r[2 * i], r[2 * i + 1] = rx, ry
        # d(s d) = s dd + d s'(e) (d . dd) / e, dd = the projection's gradient
        k = ds / e if e > 0.0 else 0.0
        for q in range(3):
            gx, gy = gr[0, q], gr[1, q]
            de = dx * gx + dy * gy
            ax[q] = sw * (s * gx + dx * k * de)
            ay[q] = sw * (s * gy + dy * k * de)
        if not fused:
            for ip in range(nact[j]):
                p = acts[j, ip]
                Jac[2 * i, p] = ax[0] * dJ[p, j, 0] + ax[1] * dJ[p, j, 1] + ax[2] * dJ[p, j, 2]
                Jac[2 * i + 1, p] = ay[0] * dJ[p, j, 0] + ay[1] * dJ[p, j, 1] + ay[2] * dJ[p, j, 2]
            continue
        used[j] = True
        for q in range(3):
            b3[j, q] += ax[q] * rx + ay[q] * ry
            for q2 in range(3):
                M3[j, q, q2] += ax[q] * ax[q2] + ay[q] * ay[q2]
    if fused:
        T = np.empty((3, P))
        for j in range(NJ):
            if not used[j]:
                continue
            n = nact[j]
            for q in range(3):  # T = M3 dJ_j^T
                for ip in range(n):
                    p = acts[j, ip]
                    T[q, ip] = (
                        M3[j, q, 0] * dJ[p, j, 0]
                        + M3[j, q, 1] * dJ[p, j, 1]
                        + (M3[j, q, 2] * dJ[p, j, 2])
                    )
            for ip in range(n):
                p = acts[j, ip]
                g[p] += dJ[p, j, 0] * b3[j, 0] + dJ[p, j, 1] * b3[j, 1] + dJ[p, j, 2] * b3[j, 2]
                for iq in range(ip, n):
                    H[p, acts[j, iq]] += (
                        dJ[p, j, 0] * T[0, iq] + dJ[p, j, 1] * T[1, iq] + dJ[p, j, 2] * T[2, iq]
                    )
    return r, Jac
