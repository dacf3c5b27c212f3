"""The fit: labelling hypotheses, Levenberg-Marquardt, coarse to fine, confidences.

``fit_body`` takes the rigid stage's answer and the silhouettes, builds the start joints of
every labelling hypothesis (as the rigid stage labelled them; arms swapped left/right; legs
swapped; both; when a hand is up by the head, each other upper chain taken as the head;
when both hands are above the head, an arms-up body at three statures and its mirror,
since the rigid stage then takes its stature from the hands; when the body is not
upright, starts built along its chains for the rigid labels and the other plausible
assignments of head, hands and feet, each mirrored, :func:`relabel_hypotheses`), fits each for a few
iterations on the 1/4 pyramid level, keeps the best two, finishes them on the 1/2 level
and answers the lower energy; with ``free_lengths`` the winner then goes on with its eight
segment lengths free too (:data:`LENGTH_LEVELS`), from the limb and trunk lengths the rigid
stage measured (:func:`measured_lengths`; the stature from its chain where that is the
longer, :func:`chain_stature`) rather than from the anthropometric sheet's alone. More starts (a take's previous frame)
come in as ``extra_starts``. A hypothesis that relabels the rigid stage's chains must win
by a margin (:data:`LR_MARGIN` times the rigid stage's left/right confidence for a
left/right swap, :data:`ALT_MARGIN` for another head or arms-up).

The solver (:func:`levenberg_marquardt`) is iteratively reweighted Gauss-Newton with
Marquardt damping. Its Jacobian is analytic (``jacobian.py``: the image terms in closed
form through the projection, every camera in one compiled call, the rows summed into the
normal equations as they are made, never stored); ``jacobian="fd"`` keeps the
first version's forward finite differences in one batched call (every perturbed parameter
vector is a row of the batch the model and the energy take) as the naive twin. The damping
is chosen among the trial steps of :data:`LM_TRIALS` (solved by a compiled Cholesky),
evaluated in one batched call. A solve ends early when an
accepted step lowers the cost by less than :data:`REL_STOP`; a coarse hypothesis far
behind the best after :data:`PRUNE_AFTER` iterations is not iterated further.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hullskel.worker.joint_set import JOINT_NAMES, segment_lengths_of
from hullskel.worker.rigid.fit.energy import (
    View,
    bilinear,
    lookup_out,
    make_views,
    n_outline,
    project,
    residuals,
)
from hullskel.worker.rigid.fit.jacobian import normal_equations
from hullskel.worker.rigid.fit.model import (
    CAPSULE_INDEX,
    CAPSULES,
    JI,
    LIMBS,
    N_LENGTHS,
    N_PARAMS,
    N_PARAMS_FREE,
    SCALED,
    BodyModel,
    limb_slice,
)
from hullskel.worker.rigid.priors import LENGTH_RATIOS
from hullskel.worker.rigid.skeleton import HEAD_BELOW_SKELETON_END
from numba import njit

#: Huber threshold, full-resolution px.
HUBER_PX = 3.0
#: ``E_cover``'s loss: Cauchy at this scale (full-resolution px; 0: the Huber of the
#: outline's). Its pull fades beyond the scale (the Huber's stays constant): a silhouette
#: region no body part is near, a cast shadow on the floor most often, no longer drags a
#: limb across the image to it (dev generator kicks under noise, the raised foot pulled
#: down to the shadow under it: 50.6 / 40.5 -> 19.7 / 25.3 mm; dev noise groups 26.1 ->
#: 20.7, MakeHuman's 33.8 -> 31.4, the clean ones level). 6 px did as well on dev (20.0 /
#: 30.5); 9 and 12 worse (MakeHuman's clean jump 36 -> 91-94 mm). The cost: a limb the
#: start misplaces far from its silhouette is pulled back less (the real capture's
#: single frames 43 -> 44 mm median here, 46 at 6 px: its starts miss an arm more often).
COVER_CAUCHY_PX = 7.5
#: Iterations per hypothesis on the coarse level, and for the two finalists on the fine one.
COARSE_ITERS, FINE_ITERS = 4, 8
LEVELS = (0.25, 0.5)
#: Relative energy margin a relabelling of the upper chains (another head, both hands up)
#: needs over the rigid labelling.
ALT_MARGIN = 0.25
#: A coarse runner-up is finished only within this factor of the best coarse energy.
FINISH_WITHIN = 1.3
#: Pruning (``fit_body(prune=True)``): after this many coarse iterations, a hypothesis
#: this many times the best (ranked) energy is not iterated further on the coarse level
#: (far above FINISH_WITHIN: ranked that far behind, none was seen to come back). After 1
#: iteration rather than the first version's 2: ~2 fewer coarse iterations a frame (of
#: ~18), the same joints on the dev split's 88 frames (generator and MakeHuman).
PRUNE_AFTER, PRUNE_RATIO = 1, 1.6
#: Relative energy margin a left/right swap needs over the rigid labelling, per unit of
#: the rigid stage's left/right confidence.
LR_MARGIN = 0.25
#: Finite-difference steps: radians for rotations, 1/1000 stature units for the translation;
#: with free lengths (``FD_STEP_FREE``) also 1e-3 of each relative length change.
FD_STEP = np.r_[np.full(3, 0.5), np.full(N_PARAMS - 3, 1e-3)]
FD_STEP_FREE = np.r_[FD_STEP, np.full(N_LENGTHS, 1e-3)]
#: When free segment lengths are fitted: "winner" (the hypotheses are fitted and ranked
#: with the given lengths, then the winner's pose and lengths together for
#: :data:`LENGTH_ITERS` more iterations on the fine level: free lengths let a wrong
#: labelling bend its bones to the silhouettes and win; a lone finalist gets its lengths
#: free in its fine fit), "fine" (the finalists' fine fits with free lengths) or "both"
#: (every fit).
LENGTH_LEVELS = "winner"
LENGTH_ITERS = 6
#: "winner": a lone finalist's fine fit frees its lengths at once (one solve of up to
#: ``fine_iters + LENGTH_ITERS`` iterations). Off: ~2 fewer iterations a frame, but two
#: dev frames of ~100 came out 25-30 mm worse (the lengths moved before the pose had
#: settled on the fine level).
LONE_FREE = False
#: Free lengths start from the rigid stage's own measurement, and are pulled to it, where
#: its joints show one (:func:`measured_lengths`): each limb's whole length (hip to ankle,
#: shoulder to wrist, left and right averaged) and the trunk's (torso to neck), within
#: :data:`MEASURED_CLIP` of the anthropometric prior; a limb's two bones keep the prior's
#: split (a straight limb does not show where its knee or elbow is). From the sheet's
#: lengths the fit does not find a body far from them (a local minimum: started from the
#: true lengths it reaches a lower energy): on the dev split's stylised figures (legs
#: 0.70-0.80 of the sheet's) the long-legged start settled with the hips 126 mm high, the
#: legs 1.27x and the trunk 0.84x the truth; dev fit MPJPE 49.8 / 74.5 / 67.9 mm (clean 7,
#: noise 7, 4 cameras) -> 22.0 / 56.9 / 42.4, MakeHuman 40.9 / 47.5 / 74.5 -> 24.4 / 36.2 /
#: 72.1 (with :data:`CHAIN_PARTS`), the generator's other groups within 1 mm.
MEASURED_CLIP = (0.7, 1.3)
#: ... less this share (log): the rigid joints measure a chain to ~4-8 %, about as much as
#: people differ from the sheet, so a measurement that close leaves the prior alone (on
#: 90 more dev frames of average and random subjects the whole measurement cost 1-2 mm a
#: group against the prior; with this dead band they are as with the prior alone, and
#: the stylised figures keep most of their gain).
MEASURED_DEADBAND = 0.08
#: The lengths measured so, each group by one factor.
MEASURED = (("hip_knee", "knee_ankle"), ("shoulder_elbow", "elbow_wrist"), ("torso_neck",))
#: Free lengths: where the rigid stage's chain from the ankles to the head centre is longer
#: than the stature (the hull's extent along up) gives it, the stature is taken from the
#: chain (:func:`chain_stature`): a crouched or jumping body's extent is short of its
#: stature (MakeHuman dev jumps: 1172 mm for 1600), and every prior and the shape scale
#: with it (dev MakeHuman, with the measured lengths: 36.4 / 41.4 / 65.1 -> 31.7 / 39.3 /
#: 62.7 mm; the other dev groups within 1 mm).
CHAIN_PARTS = ("hip_knee", "knee_ankle", "torso_neck", "neck_head")
#: "winner": the finalists' fixed-length fine fits only rank them (the winner goes on with
#: its lengths free), so they stop after this many iterations (3 of up to 8: ~3 fewer
#: iterations a frame, no worse on the dev frames).
RANK_ITERS = 3
#: The damping factors tried each iteration, in one batched call, as multiples of the
#: current one (a third, 10x, as first written, saved no iteration on the dev frames and
#: cost ~10 % of each; a failed step raises the damping 100x).
LM_TRIALS = (0.1, 1.0)
#: An accepted step that lowers the cost by less than this share ends the solve (the
#: first version's 1e-4, ``REL_STOP_FD``, stays with ``jacobian="fd"``: 3e-3 saves ~4 of
#: ~18 iterations a frame and moved no frame's MPJPE by over 1.2 mm on 48 bench frames).
REL_STOP, REL_STOP_FD = 3e-3, 1e-4
#: Silhouette samples per view (contour, interior) of ``E_cover`` on the coarse level
#: (the fine level takes ``energy.N_CONTOUR``, ``energy.N_INTERIOR``). Fewer, (60, 20),
#: saved ~4 % of a fit but reordered hypotheses: the dev split's mocap frames with given
#: lengths went from 13.9 to 17.9 mm.
COARSE_SAMPLES = (110, 40)


@dataclass
class FitResult:
    joints: dict[str, np.ndarray]
    confidence: dict[str, Any]
    hypothesis: str
    energy: float
    iterations: int
    ms: float
    energies: dict[str, float] = field(default_factory=dict)
    theta: np.ndarray | None = None
    model: BodyModel | None = None
    #: The eight segment lengths the fitted joints have (world units): fitted with
    #: ``free_lengths``, else the given ones (times an arms-up hypothesis's stature factor).
    lengths: dict[str, float] = field(default_factory=dict)
    #: How many 2-D keypoints joined the energy (``params.keypoints`` on cameras of the rig
    #: with a confidence; 0 without).
    keypoints: int = 0
    #: The limbs a re-seed moved after the winner's fit (:func:`_reseed_limbs`): limb name
    #: (``left_arm``, ``right_leg``, ...) -> "hanging", "raised" or "flipped".
    reseeded: dict[str, str] = field(default_factory=dict)


def _cover_from(n_img: int, n_out: int | None) -> int:
    """The first ``E_cover`` row: ``n_out`` (the outline's rows) where the cover term has
    its Cauchy loss, else ``n_img`` (every image row Huber)."""
    return n_img if n_out is None or COVER_CAUCHY_PX <= 0.0 else int(n_out)


def _robust(r: np.ndarray, n_img: int, n_out: int | None = None) -> tuple[float, np.ndarray]:
    """(cost, IRLS weights) of residuals ``r`` (N,): Huber on the image part (its
    ``E_cover`` rows, from ``n_out`` on, Cauchy at :data:`COVER_CAUCHY_PX`), squares on
    the priors. ``n_out``: the outline's rows (``energy.n_outline``); None: all Huber."""
    k = _cover_from(n_img, n_out)
    a = np.abs(r[:n_img])
    w = np.ones_like(r)
    w[:n_img] = np.where(a <= HUBER_PX, 1.0, HUBER_PX / np.maximum(a, 1e-12))
    w[k:n_img] = 1.0 / (1.0 + (a[k:] / max(COVER_CAUCHY_PX, 1e-12)) ** 2)
    return float(_costs_numpy(r[None], n_img, n_out)[0]), w


def _costs(R: np.ndarray, n_img: int, n_out: int | None = None) -> np.ndarray:
    """``(B,)`` costs of residual rows ``R`` ``(B, N)``: as :func:`_robust` on each row
    (compiled: ~4x cheaper than the NumPy version, :func:`_costs_numpy`, ~2 ms a frame in
    temporaries)."""
    R = np.ascontiguousarray(R, dtype=np.float64)
    k = _cover_from(n_img, n_out)
    return _costs_kernel(R, int(n_img), k, HUBER_PX, COVER_CAUCHY_PX)


def _costs_numpy(R: np.ndarray, n_img: int, n_out: int | None = None) -> np.ndarray:
    """The NumPy twin of :func:`_costs`."""
    k = _cover_from(n_img, n_out)
    a = np.abs(R[:, :n_img])
    c = np.where(a <= HUBER_PX, 0.5 * a * a, HUBER_PX * (a - 0.5 * HUBER_PX))
    q = a[:, k:] / max(COVER_CAUCHY_PX, 1e-12)
    c[:, k:] = 0.5 * COVER_CAUCHY_PX**2 * np.log1p(q * q)
    return c.sum(axis=1) + 0.5 * np.sum(R[:, n_img:] ** 2, axis=1)


@njit(cache=True)
def _costs_kernel(R, n_img, k, huber, cauchy):  # pragma: no cover - compiled
    B, N = R.shape
    out = np.zeros(B)
    c2 = 0.5 * cauchy * cauchy
    for b in range(B):
        c = 0.0
        for i in range(k):
            a = abs(R[b, i])
            c += 0.5 * a * a if a <= huber else huber * (a - 0.5 * huber)
        for i in range(k, n_img):
            q = R[b, i] / cauchy
            c += c2 * np.log1p(q * q)
        for i in range(n_img, N):
            c += 0.5 * R[b, i] * R[b, i]
        out[b] = c
    return out


def _damped_steps(A: np.ndarray, g: np.ndarray, lams: tuple[float, ...]) -> np.ndarray:
    """``(len(lams), P)`` steps ``-(A + lam diag(D)) \\ g``, ``D = diag(A) + 1e-9``, one per
    damping: compiled Cholesky (two of them ~13 us, two LAPACK calls from Python ~29 us),
    ``np.linalg.solve`` where it fails (the damped matrix is not positive definite in
    floating point), a zero step where that fails too."""
    steps, ok = _cholesky_steps(A, g, np.asarray(lams, dtype=np.float64))
    D = np.diag(A) + 1e-9
    for i in np.flatnonzero(~ok):
        try:
            steps[i] = -np.linalg.solve(A + lams[i] * np.diag(D), g)
        except np.linalg.LinAlgError:
            steps[i] = 0.0
    return steps


@njit(cache=True)
def _cholesky_steps(A, g, lams):  # pragma: no cover - compiled
    P = A.shape[0]
    steps = np.zeros((lams.shape[0], P))
    ok = np.zeros(lams.shape[0], np.bool_)
    L = np.empty((P, P))
    y = np.empty(P)
    for t in range(lams.shape[0]):
        good = True
        for i in range(P):
            for j in range(i + 1):
                acc = A[i, j]
                if i == j:
                    acc += lams[t] * (A[i, i] + 1e-9)
                for k in range(j):
                    acc -= L[i, k] * L[j, k]
                if i == j:
                    if not acc > 0.0:
                        good = False
                        break
                    L[i, i] = np.sqrt(acc)
                else:
                    L[i, j] = acc / L[j, j]
            if not good:
                break
        if not good:
            continue
        for i in range(P):  # L y = -g
            acc = -g[i]
            for k in range(i):
                acc -= L[i, k] * y[k]
            y[i] = acc / L[i, i]
        for i in range(P - 1, -1, -1):  # L^T x = y
            acc = y[i]
            for k in range(i + 1, P):
                acc -= L[k, i] * steps[t, k]
            steps[t, i] = acc / L[i, i]
        ok[t] = True
    return steps, ok


def _fd_step(n: int) -> np.ndarray:
    return FD_STEP if n == N_PARAMS else FD_STEP_FREE


def jacobian(model: BodyModel, views: list[View], theta: np.ndarray) -> np.ndarray:
    """``(N, P)`` forward-difference Jacobian in one batched evaluation (row 0 is theta)."""
    h = _fd_step(len(theta))
    T = np.vstack([theta[None], theta[None] + np.diag(h)])
    R, _ = residuals(model, views, T)
    return ((R[1:] - R[0]) / h[:, None]).T


@njit(cache=True)
def _normal_equations(J, w, r):  # pragma: no cover - compiled
    """``(J^T W J, J^T W r)`` of the Jacobian ``J`` (N, P), weights ``w``."""
    N, P = J.shape
    A = np.zeros((P, P))
    g = np.zeros(P)
    col = np.empty(P)
    for n in range(N):
        live = False
        for i in range(P):
            col[i] = J[n, i]
            if col[i] != 0.0:
                live = True
        if not live:
            continue
        wn = w[n]
        for i in range(P):
            ci = col[i] * wn
            if ci == 0.0:
                continue
            g[i] += ci * r[n]
            for j in range(i, P):
                A[i, j] += ci * col[j]
    for i in range(P):
        for j in range(i):
            A[i, j] = A[j, i]
    return A, g


def levenberg_marquardt(
    model: BodyModel,
    views: list[View],
    theta0: np.ndarray,
    iterations: int,
    lam: float = 1e-2,
    jacobian: str = "analytic",
    state: dict | None = None,
    rel_stop: float = REL_STOP,
    keypoints=None,
) -> tuple[np.ndarray, float, int]:
    """(theta, cost, iterations done) after at most ``iterations`` LM steps.

    ``state``: a dict the solve leaves its damping (``lam``) in and whether it stopped on
    a small change (``converged``): a later call from the returned theta with that ``lam``
    goes on exactly as one longer solve would.

    ``jacobian``: "analytic" (the normal equations of the analytic Jacobian, fused:
    :func:`hullskel.worker.rigid.fit.jacobian.normal_equations`) or "fd" (the batched
    forward differences of :data:`FD_STEP` and :func:`_normal_equations`, the naive twin).

    ``keypoints``: a ``keypoints.Keypoints`` whose robust reprojection term joins the cost
    (its rows after the priors', in both Jacobians)."""
    theta = np.asarray(theta0, dtype=np.float64).copy()
    kp = keypoints if keypoints is not None and len(keypoints) else None

    def all_residuals(T: np.ndarray) -> tuple[np.ndarray, int]:
        R, n = residuals(model, views, T)
        if kp is None:
            return R, n
        return np.hstack([R, kp.residuals(model.pose(T).joints)]), n

    if jacobian not in ("analytic", "fd"):
        raise ValueError(f"jacobian must be 'analytic' or 'fd', got {jacobian!r}")
    n_out = n_outline(views, model)

    def linearise(th: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """(r (N,), J^T W J (P, P), J^T W r (P,), n_img) at ``th``, ``W`` the IRLS
        weights of the robust losses at ``r`` (:func:`_robust`)."""
        if jacobian == "analytic":
            # fused: the Jacobian's rows go into the normal equations as they are made
            return normal_equations(model, views, th, HUBER_PX, kp, COVER_CAUCHY_PX)
        h = _fd_step(len(th))
        T = np.vstack([th[None], th[None] + np.diag(h)])
        R, n = all_residuals(T)
        J = np.ascontiguousarray(((R[1:] - R[0]) / h[:, None]).T)
        _, w = _robust(R[0], n, n_out)
        # compiled, not BLAS: a threaded BLAS on a loaded machine costs ~10x on this size;
        # the many all-zero columns (covered samples, outline points inside) are skipped
        A, g = _normal_equations(J, w, R[0])
        return R[0], A, g, n

    done = 0
    r, A, g, n_img = linearise(theta)
    cost = float(_costs(r[None], n_img, n_out)[0])
    for _ in range(iterations):
        lams = tuple(lam * f for f in LM_TRIALS)
        trial = theta[None] + _damped_steps(A, g, lams)
        Rt, _ = all_residuals(trial)
        ct = _costs(Rt, n_img, n_out)
        k = int(np.argmin(ct))
        done += 1
        if ct[k] < cost:
            rel = (cost - ct[k]) / max(cost, 1e-12)
            theta = trial[k]
            lam = max(lams[k], 1e-6)
            if rel < rel_stop:
                cost = float(ct[k])
                if state is not None:
                    state["converged"] = True
                break
            if done == iterations:  # no step follows: the linearisation would go unused
                cost = float(ct[k])
                break
            r, A, g, _ = linearise(theta)
            cost = float(_costs(r[None], n_img, n_out)[0])
        else:
            lam = min(lam * 100.0, 1e6)
    if state is not None:
        state["lam"] = lam
        state.setdefault("converged", False)
    return theta, cost, done


# --------------------------------------------------------------------------- shape


def estimate_radius_scale(
    model: BodyModel, views: list[View], head: np.ndarray | None = None
) -> np.ndarray:
    """(K,) radius factors: each limb bone's half-width in the silhouettes along its start
    axis (the lower quartile over the views, so that views where it merges with the trunk
    do not count) over the model's radius; left and right averaged, within 0.7..1.4.
    With ``head`` (the rigid stage's head centre, world units) the head capsule's too
    (:data:`HEAD_SCALE_CLIP`): a head far from the sheet's size (CesiumMan's is twice as
    wide) is otherwise covered by lifting the chest into it."""
    scale = np.ones(len(CAPSULES))
    if not views:
        return scale
    pose = model.pose(np.zeros((1, N_PARAMS)))
    idx = [CAPSULE_INDEX[name] for name in SCALED]
    ts = np.array([0.3, 0.5, 0.7])
    a, b = pose.a[0, idx], pose.b[0, idx]  # (n, 3)
    X = a[:, None] + ts[None, :, None] * (b - a)[:, None]  # (n, 3 stations, 3)
    r_model = (
        model.radii[idx, 0][:, None]
        + ts[None] * (model.radii[idx, 1] - model.radii[idx, 0])[:, None]
    )
    per_view = np.empty((len(views), len(idx)))
    for iv, v in enumerate(views):
        uv, z = project(v, X)
        r_world = bilinear(v.dt_in, uv) / (v.f * v.scale) * z
        per_view[iv] = np.median(r_world / r_model, axis=1)
    q = np.percentile(per_view, 25, axis=0)
    ratios = {name: float(q[i]) for i, name in enumerate(SCALED)}
    for name in SCALED:
        other = name.replace("left", "right") if "left" in name else name.replace("right", "left")
        scale[CAPSULE_INDEX[name]] = float(np.clip(0.5 * (ratios[name] + ratios[other]), 0.7, 1.4))
    if head is not None:
        ih = CAPSULE_INDEX["head"]
        neck = pose.joints[0, JI["neck"]]  # the model's neck at the start pose
        centre = np.asarray(head, dtype=np.float64)
        r = [_half_width(v, centre, neck) for v in views]
        q = float(np.median(r)) / model.radii[ih, 0]
        scale[ih] = float(np.clip(q, *HEAD_SCALE_CLIP))
    return scale


#: The head capsule's radius factor from the silhouettes (:func:`_half_width` at the rigid
#: stage's head centre, the median over the views, over the model's radius: a capsule's
#: half-width is its radius in every view, so the sheet's head gives ~1: three dev
#: generator walks 0.96-0.98, a dev MakeHuman walk 1.07) within these factors: CesiumMan-like cartoon heads are over twice the
#: sheet's across (uncovered, the fit lifted the chest into the head's lower part). The
#: first version, the inside distance at the head centre (lower quartile) over a share of
#: the model's radius fitted to the generator's heads (0.82), did about as well on the dev
#: split (within 1 mm a group) but read the cartoon heads' smallest half-width only.
HEAD_SCALE_CLIP = (0.8, 2.5)


def _half_width(v: View, centre: np.ndarray, neck: np.ndarray) -> float:
    """Half the silhouette's width (world units at ``centre``'s depth) through the
    projected ``centre``, across the projected ``neck`` -> ``centre`` line: the run of
    foreground pixels each way, found by stepping by the inside distance (sphere tracing
    on ``v.dt_in``)."""
    (c, n), z = project(v, np.stack([centre, neck]))
    d = c - n
    nd = float(np.hypot(*d))
    perp = np.array([-d[1], d[0]]) / nd if nd > 1e-6 else np.array([1.0, 0.0])
    total = 0.0
    for sg in (1.0, -1.0):
        t = 0.0
        for _ in range(64):
            dt = float(bilinear(v.dt_in, c + sg * t * perp))
            if dt < 0.75:
                break
            t += max(dt - 0.5, 0.5)
        total += t
    return 0.5 * total / (v.f * v.scale) * float(z[0])


# --------------------------------------------------------------------------- hypotheses

_ARM = ("shoulder", "elbow", "wrist")
_LEG = ("hip", "knee", "ankle")


def _swap(joints: dict[str, np.ndarray], parts: tuple[str, ...]) -> dict[str, np.ndarray]:
    out = dict(joints)
    for j in parts:
        out[f"left_{j}"], out[f"right_{j}"] = joints[f"right_{j}"], joints[f"left_{j}"]
    return out


def _chain(path, origin: np.ndarray, l1: float, l2: float, fallback: np.ndarray):
    """Two joints stepped along ``path`` from ``origin`` (bone lengths ``l1``, ``l2``), the
    second from where the first was found; straight along ``fallback`` without a path."""
    from hullskel.worker.rigid.joints import step_along

    if path is None or len(path) == 0:
        return origin + l1 * fallback, origin + (l1 + l2) * fallback
    p = np.asarray(path, float).reshape(-1, 3)
    j1, k, _ = step_along(p, origin, l1)
    j2, _, _ = step_along(p, j1, l2, start=k)
    return j1, j2


def hypotheses(
    start: dict[str, np.ndarray],
    segments: dict[str, np.ndarray] | None,
    lengths: dict[str, float],
    up: np.ndarray,
    scales: tuple[float, ...] = (1.0,),
) -> list[tuple]:
    """(name, start joints[, stature factor]) of every labelling worth a coarse fit."""
    J = {n: np.asarray(start[n], dtype=np.float64) for n in JOINT_NAMES}
    out: list[tuple] = [
        ("rigid", J),
        ("arms_swapped", _swap(J, _ARM)),
        ("legs_swapped", _swap(J, _LEG)),
        ("both_swapped", _swap(J, _ARM + _LEG)),
    ]
    if not segments:
        return out
    up = np.asarray(up, float) / max(np.linalg.norm(up), 1e-12)
    out += relabel_hypotheses(J, segments, lengths, up)
    neck = J["neck"]
    spine = np.asarray(segments.get("spine", []), float).reshape(-1, 3)
    arms = {
        s: np.asarray(segments.get(f"{s}_arm", []), float).reshape(-1, 3) for s in ("left", "right")
    }
    if len(spine) == 0 or any(len(a) == 0 for a in arms.values()):
        return out
    top = {s: max(float(a[-1] @ up), float(J[f"{s}_wrist"] @ up)) for s, a in arms.items()}
    if max(top.values()) < float(neck @ up) + 0.5 * lengths["neck_head"]:
        return out  # no hand up by the head: the head chain is not in doubt
    k = int(np.argmin(np.linalg.norm(spine - neck, axis=1)))
    chains = {"spine": np.vstack([neck[None], spine[k:]]), **arms}
    lat = J["left_shoulder"] - J["right_shoulder"]
    for head_from in ("left", "right"):
        rest = [c for c in ("spine", "left", "right") if c != head_from]
        # the two chains left become the arms, by their ends' side of the chest
        rest.sort(key=lambda c: -float(chains[c][-1] @ lat))
        H = dict(J)
        H["head"] = _chain(chains[head_from], neck, lengths["neck_head"], 0.0, up)[0]
        for side, c in zip(("left", "right"), rest, strict=True):
            H[f"{side}_elbow"], H[f"{side}_wrist"] = _chain(
                chains[c], J[f"{side}_shoulder"], lengths["shoulder_elbow"],
                lengths["elbow_wrist"], up,
            )  # fmt: skip
        out.append((f"head_from_{head_from}_arm", H))
        hanging = _head_on_chain_arms_hanging(J, chains[head_from][-1], lengths, up)
        if hanging is not None:
            out.append((f"head_from_{head_from}_arm_hanging", hanging))
    out += arms_up_hypotheses(J, segments, lengths, up, scales)
    return out


#: The joints that move with the trunk when a start slides or turns it.
_TRUNK = ("torso", "neck", "left_shoulder", "right_shoulder", "left_hip", "right_hip")


def _head_slide(end: np.ndarray, neck: np.ndarray, axis: np.ndarray, L: dict[str, float]) -> float:
    """How far (world, along the unit ``axis``) the trunk slides for its head to sit where
    a head's chain ends: the chain ends inside the head a little past its centre (the rigid
    stage's HEAD_BELOW_SKELETON_END statures; the stature from the legs by the sheet's share)."""
    past = HEAD_BELOW_SKELETON_END * (L["hip_knee"] + L["knee_ankle"]) / _LEG_SHARE
    return float((end - neck) @ axis) - L["neck_head"] - past


#: An arm hanging at this many radians out from the trunk's side (a relaxed stance:
#: ANTHROPOMETRY.md's arms hang close to the thighs).
HANG_OUT = 0.15


def _head_on_chain_arms_hanging(
    J: dict[str, np.ndarray], end: np.ndarray, lengths: dict[str, float], up: np.ndarray
) -> dict[str, np.ndarray] | None:
    """A start whose head is at the end of an arm's chain and whose arms hang: the
    trunk slid along ``up`` until its head sits where the chain ends (as
    :func:`_start_from_ends` slides it), both arms straight down, :data:`HANG_OUT` out
    from the side. Why: an arm held against the trunk merges with it in the hull, so the
    rigid stage may take the head's chain for an arm and end its spine on a shoulder,
    the neck a head's length low (test generator, standing under noise: the neck 148 mm
    low, the hanging arm followed up the spine); the head-from-arm start keeps that neck
    and arm. None where the chain ends below that head (it would slide the trunk down)."""
    slide = _head_slide(end, J["neck"], up, lengths)
    if slide < 0.0:
        return None
    H = dict(J)
    for n in _TRUNK:
        H[n] = J[n] + slide * up
    H["head"] = H["neck"] + lengths["neck_head"] * up
    return _arms_hanging(H, lengths, up)


#: Limb re-seeds (:func:`_reseed_limbs`): coarse iterations of each (0: none); a re-seed
#: further than this factor behind the fit after its first iteration is dropped there;
#: fine iterations after one is kept.
RESEED_ITERS, RESEED_PRUNE, RESEED_POLISH = 3, 1.5, 2
#: The limbs in the order they are re-seeded (LIMBS' indices): the arms first, whose seeds
#: move them most, then the legs' flips (legs first: a dev stylised 4-camera kick 21.1 ->
#: 36.4 mm, MakeHuman's 4-camera group 46.0 -> 46.4).
_RESEED_ORDER = (2, 3, 0, 1)


#: On an upright body each bent limb is re-seeded with its elbow or knee flipped as well
#: (:func:`_elbow_flipped`): dev generator punch 53.4 -> 15.3 mm (the left elbow bent up
#: where it hangs, 356 mm off), a stylised 4-camera kick 44.7 -> 21.1, MakeHuman's
#: 4-camera jump 51.9 -> 32.7 and punch 149 -> 116 (the knees' flips: the kick and the
#: punch); on bodies that are not upright the elbows' flips cost dev MakeHuman's crawls
#: and rolls 16-20 mm each, so there none is tried.
FLIP_SEEDS = True
#: A bent limb's flipped seed (:func:`_elbow_flipped`) only where it bends by more than this
#: many radians.
FLIP_MIN_BEND = 0.35


def _elbow_flipped(
    model: BodyModel, theta: np.ndarray, k: int, J: np.ndarray | None = None
) -> np.ndarray | None:
    """``theta`` with limb ``k``'s middle joint (elbow, knee) turned half a turn about the
    line from its root to its end, the end kept: the two bones' other solution for the same
    end, which the silhouettes of a bent limb seen edge-on hardly tell apart. None for a
    limb bent by less than :data:`FLIP_MIN_BEND`. ``J``: the joints ``theta`` poses, where
    the caller has them."""
    J = model.pose(np.asarray(theta)[None]).joints[0] if J is None else J
    _name, j1, j2, j3, _parent = LIMBS[k]
    a, e, w = J[JI[j1]], J[JI[j2]], J[JI[j3]]
    u1, u2 = _unit3(e - a, np.zeros(3)), _unit3(w - e, np.zeros(3))
    if float(u1 @ u2) > math.cos(FLIP_MIN_BEND):
        return None
    axis = _unit3(w - a, u1)
    v = e - a
    e2 = a + 2.0 * float(v @ axis) * axis - v  # v turned half a turn about the axis
    t = theta.copy()
    t[limb_slice(k)] = model.limb_params_for(theta, k, _unit3(e2 - a, u1), _unit3(w - e2, u2))
    return t


def _hang_dir(shoulder: np.ndarray, neck: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The unit direction an arm hangs along from ``shoulder``: minus the unit ``up``,
    :data:`HANG_OUT` out from the trunk's side (the neck-to-shoulder line made level)."""
    side = shoulder - neck
    side = side - float(side @ up) * up
    return _unit3(-up + HANG_OUT * _unit3(side, np.zeros(3)), -up)


def _hanging_params(
    model: BodyModel, theta: np.ndarray, k: int, up: np.ndarray, J: np.ndarray | None = None
) -> np.ndarray:
    """Limb ``k``'s (an arm's) four parameters that hold it straight along minus ``up``
    from its shoulder (hanging; ``-up``: raised), :data:`HANG_OUT` out from the trunk's
    side, the body posed by ``theta`` (joints ``J``, where the caller has them)."""
    J = model.pose(np.asarray(theta)[None]).joints[0] if J is None else J
    up = np.asarray(up, dtype=np.float64) / max(float(np.linalg.norm(up)), 1e-12)
    d = _hang_dir(J[JI[LIMBS[k][1]]], J[JI["neck"]], up)
    return model.limb_params_for(theta, k, d, d)


def _arms_hanging(
    J: dict[str, np.ndarray], lengths: dict[str, float], up: np.ndarray
) -> dict[str, np.ndarray]:
    """``J`` with both arms straight down from their shoulders (:func:`_hang_dir`, the unit
    ``up``)."""
    H = dict(J)
    for s in ("left", "right"):
        d = _hang_dir(H[f"{s}_shoulder"], H["neck"], up)
        H[f"{s}_elbow"] = H[f"{s}_shoulder"] + lengths["shoulder_elbow"] * d
        H[f"{s}_wrist"] = H[f"{s}_elbow"] + lengths["elbow_wrist"] * d
    return H


#: Stature factors tried for the arms-up template when the subject's size is not given:
#: raised arms lengthen the hull's extent, which the rigid stage's stature is taken from
#: (fingertips of straight raised arms are ~1.26 statures up).
ARMS_UP_SCALES = (1.0, 1 / 1.12, 1 / 1.25)


def arms_up_hypotheses(
    J: dict[str, np.ndarray],
    segments: dict[str, np.ndarray],
    lengths: dict[str, float],
    up: np.ndarray,
    scales: tuple[float, ...] = (1.0,),
) -> list[tuple[str, dict[str, np.ndarray], float]]:
    """Both hands up: the two highest upper chain ends are the hands, the spine stands
    straight up from the torso joint with the head on top, the legs follow their chains;
    one start per stature factor in ``scales`` (name, joints, factor)."""
    ends = [
        np.asarray(segments[k], float).reshape(-1, 3)[-1]
        for k in ("spine", "left_arm", "right_arm")
    ]
    ends.sort(key=lambda e: -float(e @ up))
    hands = ends[:2]
    torso = J["torso"]
    if min(float(h @ up) for h in hands) < float(torso @ up) + (
        lengths["torso_neck"] + lengths["neck_head"]
    ):
        return []  # not both hands above the head
    lat = J["left_hip"] - J["right_hip"]
    lat = lat - up * float(lat @ up)
    if np.linalg.norm(lat) < 1e-9:
        lat = hands[0] - hands[1]
        lat = lat - up * float(lat @ up)
    lat = lat / max(np.linalg.norm(lat), 1e-12)
    hands.sort(key=lambda h: -float(h @ lat))  # left hand first
    out = []
    for f in scales:
        L = {k: v * f for k, v in lengths.items()}
        H = dict(J)
        neck = torso + L["torso_neck"] * up
        H["neck"], H["head"] = neck, neck + L["neck_head"] * up
        for side, sg, hand in (("left", 1.0, hands[0]), ("right", -1.0, hands[1])):
            sh = neck + sg * L["neck_shoulder"] * lat
            el = sh + L["shoulder_elbow"] * _unit3(hand - sh, up)
            H[f"{side}_shoulder"], H[f"{side}_elbow"] = sh, el
            H[f"{side}_wrist"] = el + L["elbow_wrist"] * _unit3(hand - el, up)
            hip = torso + L["torso_hip"] * _unit3(J[f"{side}_hip"] - torso, -up)
            H[f"{side}_hip"] = hip
            H[f"{side}_knee"], H[f"{side}_ankle"] = _chain(
                segments.get(f"{side}_leg"), hip, L["hip_knee"], L["knee_ankle"], -up
            )
        out.append((f"arms_up_x{f:.2f}", H, f))
        # left and right come from the rigid stage's hips, which its anatomy rules gave
        # with the arms in doubt: the mirrored body too
        out.append((f"arms_up_x{f:.2f}_both_swapped", _swap(H, _ARM + _LEG), f))
    return out


def measured_lengths(
    start: dict[str, np.ndarray],
    prior: dict[str, float],
    clip: tuple[float, float] = MEASURED_CLIP,
    deadband: float = MEASURED_DEADBAND,
) -> dict[str, float]:
    """The eight segment lengths (world units) the free-length fit starts from: ``prior``
    (anthropometric, the rigid stage's stature) with each group of :data:`MEASURED` (the
    legs, the arms, ``torso_neck``) scaled towards its length on the start joints
    ``start`` (the rigid stage's, measured on the hull's paths): by the ratio of the two
    within ``clip``, its log less ``deadband`` towards 0 (0: the measurement itself); a
    limb's two bones by one factor, so its split stays the prior's."""
    m = segment_lengths_of(start)
    out = dict(prior)
    for group in MEASURED:
        have = sum(float(m[k]) for k in group)
        want = sum(float(prior[k]) for k in group)
        if not (have > 0.0 and want > 0.0 and math.isfinite(have)):
            continue
        lf = math.log(float(np.clip(have / want, *clip)))
        f = math.exp(math.copysign(max(abs(lf) - deadband, 0.0), lf))
        for k in group:
            out[k] = float(prior[k]) * f
    return out


def chain_stature(start: dict[str, np.ndarray], prior: dict[str, float], height: float) -> float:
    """The stature (world units) the start joints' chain from the ankles to the head
    centre gives (legs, ``torso_neck``, ``neck_head``: :data:`CHAIN_PARTS`), over the share
    of ``height`` the ``prior`` lengths give that chain (0.836 for the sheet's); ``height``
    where the joints do not give one."""
    m = segment_lengths_of(start)
    have = sum(float(m[k]) for k in CHAIN_PARTS)
    want = sum(float(prior[k]) for k in CHAIN_PARTS) / float(height)
    return have / want if have > 0.0 and want > 0.0 and math.isfinite(have) else float(height)


#: The rigid stage's trunk (hip midpoint to neck) at a cosine with up below this is a body
#: that is not upright (as the rigid stage's ``UPRIGHT_COS``, 53 deg): its chains' labels
#: are in doubt, and :func:`relabel_hypotheses` tries the others.
RELABEL_COS = 0.6
#: Starts tried, each with its mirror: the rigid labels rebuilt, and the most plausible
#: relabellings by :func:`_reach_excess`.
RELABEL_KEEP = 3
#: A relabelling whose chain ends lie farther than their limbs reach, by more than this
#: many leg lengths (hip to ankle) in all, is not tried.
RELABEL_SLACK = 0.5
#: An upright body whose leg chain ends more than this many leg lengths above its hip
#: gets the relabelled starts too: dev MakeHuman's punch with four cameras (the punching
#: arm taken for a leg) 256 -> 151 mm, its 4-camera group 68.9 -> 55.8; no other dev frame
#: changed, nor with -0.25.
LEG_RAISED = 0.0
#: An arm's and a leg's chain reach this many times shoulder-to-wrist and hip-to-ankle
#: (ANTHROPOMETRY.md: a hand is 0.108 H, 0.33 of the arm's 0.33 H; a foot's toes lie
#: 0.12 H beyond the ankle, 0.25 of the leg's 0.49 H).
CHAIN_REACH = (1.33, 1.25)
_CHAINS = ("spine", "left_arm", "right_arm", "left_leg", "right_leg")
_LEG_SHARE = LENGTH_RATIOS["hip_knee"] + LENGTH_RATIOS["knee_ankle"]  # of the stature


def _upright(trunk: np.ndarray, up: np.ndarray) -> bool:
    """Whether a trunk (hip midpoint to neck, world) is within :data:`RELABEL_COS` of
    ``up``."""
    return float(trunk @ up) >= RELABEL_COS * float(np.linalg.norm(trunk) * np.linalg.norm(up))


def _reflect(p: np.ndarray, centre: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``p`` mirrored through the plane through ``centre`` normal to the unit ``axis``."""
    return p - 2.0 * float((p - centre) @ axis) * axis


def _limb_to(
    base: np.ndarray, path: np.ndarray, l1: float, l2: float, beyond: float, fallback: np.ndarray
):
    """Two joints (middle, distal) of a limb from ``base`` along a chain whose far end
    ``path[-1]`` lies ``beyond`` (world: the hand or foot) past the distal joint: the
    distal joint towards the chain point that far back from the end, the middle joint
    towards the point ``l2`` back from there (the limb bends where its chain does), bone
    lengths ``l1``, ``l2``; straight out to an end beyond reach. Only directions matter
    to the fit's start."""
    from hullskel.worker.rigid.joints import step_along

    if len(path) < 2:
        tip = path[-1] if len(path) else base + (l1 + l2) * fallback
        u = _unit3(tip - base, fallback)
        return base + l1 * u, base + (l1 + l2) * u
    rev = path[::-1]
    end, k, _ = step_along(rev, rev[0], beyond)
    if float(np.linalg.norm(end - base)) >= l1 + l2:
        u = _unit3(end - base, fallback)
        return base + l1 * u, base + (l1 + l2) * u
    bend = step_along(rev, end, l2, start=k)[0]
    mid = base + l1 * _unit3(bend - base, _unit3(end - base, fallback))
    return mid, mid + l2 * _unit3(end - mid, fallback)


def _reach_excess(ends: dict[str, np.ndarray], J: dict[str, np.ndarray], L: dict[str, float]):
    """How far (world) the chain ends labelled hands, feet and head in ``ends`` lie beyond
    what their limbs reach from ``J``'s shoulders, hips and neck, summed."""
    ex = max(0.0, float(np.linalg.norm(ends["spine"] - J["neck"])) - 1.5 * L["neck_head"])
    # a chain runs on through the hand or the foot: to the fingertips or the toes
    arm = CHAIN_REACH[0] * (L["shoulder_elbow"] + L["elbow_wrist"])
    leg = CHAIN_REACH[1] * (L["hip_knee"] + L["knee_ankle"])
    for side in ("left", "right"):
        ex += max(0.0, float(np.linalg.norm(ends[f"{side}_arm"] - J[f"{side}_shoulder"])) - arm)
        ex += max(0.0, float(np.linalg.norm(ends[f"{side}_leg"] - J[f"{side}_hip"])) - leg)
    return ex


def relabel_hypotheses(
    J: dict[str, np.ndarray],
    segments: dict[str, np.ndarray],
    lengths: dict[str, float],
    up: np.ndarray,
) -> list[tuple[str, dict[str, np.ndarray]]]:
    """Starts for a body that is not upright (its trunk more than 53 deg from ``up``, or an
    upright answer whose chains end beyond its limbs' reach or with a leg's chain ending
    above its hip, :data:`LEG_RAISED`): the rigid stage labelled its
    five chains (spine, arms, legs) from the shape alone, and may have taken a leg for an
    arm or the head's end of the trunk for the pelvis', or placed the joints off its
    chains. Each assignment of the five chain ends to head, hands and feet is a start
    built from the chains (:func:`_start_from_ends`): the rigid stage's own labels
    (``head_from_spine_rebuilt``) and the :data:`RELABEL_KEEP` - 1 other assignments whose
    ends their limbs reach best (``head_from_<chain>_legs_from_<chain>_<chain>``), each
    also mirrored (``..._mirrored``: left and right exchanged). All are ranked as
    relabellings (``ALT_MARGIN``, the prior lengths). An upright answer whose chains its
    limbs reach gets none (nothing added to its fit)."""
    import itertools

    paths = {k: np.asarray(segments.get(k, []), float).reshape(-1, 3) for k in _CHAINS}
    if any(len(p) == 0 for p in paths.values()):
        return []
    hip_mid = 0.5 * (J["left_hip"] + J["right_hip"])
    a = J["neck"] - hip_mid
    if np.linalg.norm(a) < 1e-9:
        return []
    leg = lengths["hip_knee"] + lengths["knee_ankle"]
    if _upright(a, up):
        # upright: the rigid stage's labels lean on up, and hold -- unless its chains end
        # beyond its limbs' reach (a body curled upside down in a roll, taken as upright)
        labelled = {k: p[-1] for k, p in paths.items()}
        # ... or a leg's chain ends above its hip (an arm reaching forward, taken for a
        # leg where four cameras merge the legs into one column)
        raised = max(float((paths[f"{s}_leg"][-1] - J[f"{s}_hip"]) @ up) for s in ("left", "right"))
        if (
            _reach_excess(labelled, J, lengths) <= RELABEL_SLACK * leg
            and raised <= LEG_RAISED * leg
        ):
            return []
    a = a / np.linalg.norm(a)
    centre = 0.5 * (J["neck"] + hip_mid)
    cands = []
    own: list[tuple[str, dict[str, np.ndarray]]] = []
    for head in _CHAINS:
        rest = [c for c in _CHAINS if c != head]
        for legs in itertools.combinations(rest, 2):
            arms = tuple(c for c in rest if c not in legs)
            H, ex = _start_from_ends(J, paths, head, arms, legs, a, centre, lengths)
            if head == "spine" and legs == ("left_leg", "right_leg"):
                # the rigid stage's own labels, its joints placed anew along its chains:
                # ranked as a relabelling (with its margin, from the prior lengths; without
                # them it won wrongly on dev crawls and spins, 21 -> 98 mm)
                own = [("head_from_spine_rebuilt", H)]
                own.append(("head_from_spine_rebuilt_mirrored", _swap(H, _ARM + _LEG)))
            elif ex <= RELABEL_SLACK * leg:
                cands.append((ex, f"head_from_{head}_legs_from_{legs[0]}_{legs[1]}", H))
    cands.sort(key=lambda c: c[0])
    out = own
    for _, name, H in cands[: RELABEL_KEEP - 1]:
        out += [(name, H), (f"{name}_mirrored", _swap(H, _ARM + _LEG))]
    return out


def _start_from_ends(
    J: dict[str, np.ndarray],
    paths: dict[str, np.ndarray],
    head: str,
    arms: tuple[str, str],
    legs: tuple[str, str],
    a: np.ndarray,
    centre: np.ndarray,
    L: dict[str, float],
) -> tuple[dict[str, np.ndarray], float]:
    """Start joints with the chain ``head`` ending in the head, ``arms`` in the hands and
    ``legs`` in the feet, and how far those ends lie beyond reach (:func:`_reach_excess`).

    The trunk keeps the rigid stage's line ``a`` (unit, pelvis to neck, through
    ``centre``), turned end for end when the head's chain ends on the pelvis' side (the
    trunk joints mirrored through ``centre``), and slides along it until the head is
    where its chain ends; each limb reaches from its shoulder or hip towards its chain's
    end (:func:`_limb_to`), the nearer end to the left one."""
    ends = {k: p[-1] for k, p in paths.items()}
    flip = float((ends[head] - centre) @ a) < 0.0
    axis = -a if flip else a
    H = dict(J)
    if flip:
        H.update({n: _reflect(J[n], centre, a) for n in _TRUNK})
    slide = _head_slide(ends[head], H["neck"], axis, L)
    for n in _TRUNK:
        H[n] = H[n] + slide * axis
    H["head"] = H["neck"] + L["neck_head"] * _unit3(ends[head] - H["neck"], axis)
    lab = {"spine": ends[head]}
    for kind, pair, bones in (
        ("arm", arms, ("shoulder", "elbow", "wrist")),
        ("leg", legs, ("hip", "knee", "ankle")),
    ):
        base = [H[f"{s}_{bones[0]}"] for s in ("left", "right")]
        e0, e1 = ends[pair[0]], ends[pair[1]]
        keep = np.linalg.norm(e0 - base[0]) + np.linalg.norm(e1 - base[1])
        swap = np.linalg.norm(e1 - base[0]) + np.linalg.norm(e0 - base[1])
        order = pair if keep <= swap else pair[::-1]
        l1, l2 = L[f"{bones[0]}_{bones[1]}"], L[f"{bones[1]}_{bones[2]}"]
        beyond = (CHAIN_REACH[kind == "leg"] - 1.0) * (l1 + l2)
        for side, c, b in zip(("left", "right"), order, base, strict=True):
            lab[f"{side}_{kind}"] = ends[c]
            H[f"{side}_{bones[1]}"], H[f"{side}_{bones[2]}"] = _limb_to(
                b, paths[c], l1, l2, beyond, -axis
            )
    return H, _reach_excess(lab, H, L)


def _unit3(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.asarray(fallback, float)


# --------------------------------------------------------------------------- the fit


def fit_body(
    rig,
    silhouettes: dict[str, np.ndarray],
    start: dict[str, np.ndarray],
    height: float,
    segments: dict[str, np.ndarray] | None = None,
    lengths: dict[str, float] | None = None,
    up: np.ndarray | None = None,
    rigid_confidence: dict[str, Any] | None = None,
    coarse_iters: int = COARSE_ITERS,
    fine_iters: int = FINE_ITERS,
    keep: int = 2,
    scale_free: bool = False,
    jacobian: str = "analytic",
    prune: bool | None = None,
    extra_starts: dict[str, dict[str, np.ndarray]] | None = None,
    free_lengths: bool | None = None,
    fill_holes: int | None = 0,
    keypoints: dict[str, dict[str, Any]] | None = None,
) -> FitResult:
    """Fit the body model to the silhouettes from the rigid stage's joints ``start``.

    ``lengths``: segment lengths (``params.subject.segment_lengths`` completed by the
    rigid stage's); None measures them on ``start``. ``height``: the stature the shape
    scales with. ``scale_free``: the subject's size was not given, so hypotheses may try
    other statures (the arms-up ones do). ``jacobian``: "analytic" (the default) or "fd"
    (the finite-difference twin, the fit as it was first written: slower, same answers to
    within the solver's noise; with it, the first version's early stop, ``REL_STOP_FD``,
    and no pruning). ``prune``: stop the coarse fit of a hypothesis after
    :data:`PRUNE_AFTER` iterations when it is :data:`PRUNE_RATIO` times behind the best
    (such never gets finished); None: on with the analytic Jacobian, off with "fd".
    ``extra_starts``: more start poses (name -> the 15 joints of ``JOINT_NAMES``, world
    units), e.g. a take's previous frame; each is one more hypothesis, named
    ``"extra:<name>"`` in the result, ranked without a relabelling margin.
    ``free_lengths``: fit the eight segment lengths too (left and right shared), from
    ``lengths`` as the prior, measured on ``start`` where it shows them
    (:func:`measured_lengths`: limbs and trunk, for the hypotheses that keep the rigid
    stage's chains; pulled to those by ``energy.W_LEN``, within ``energy.LEN_BOUND``); False holds
    them (the subject's lengths were given); None: free when ``scale_free``. The result's
    ``lengths`` are those of the fitted joints. ``fill_holes``: silhouette holes up to
    this many px are filled first, as the carve fills them (``params.fill_holes``, see
    :func:`hullskel.worker.rigid.fit.energy.make_views`; 0: the silhouettes as given).
    ``keypoints``: 2-D keypoints (``params.keypoints``: camera -> joint -> ``[x, y,
    confidence]``, full-res px): their robust reprojection term
    (:mod:`hullskel.worker.rigid.fit.keypoints`) joins the energy of every fit, and the
    hypotheses are ranked with it outside the relabelling margins (the margins weigh the
    silhouettes' say against the rigid stage's labels; keypoints are evidence of their own).
    """
    from hullskel.worker.rigid.fit.keypoints import make_keypoints

    kp = make_keypoints(rig, keypoints)
    if prune is None:
        prune = jacobian != "fd"
    if free_lengths is None:
        free_lengths = scale_free
    n_coarse = N_PARAMS_FREE if free_lengths and LENGTH_LEVELS == "both" else N_PARAMS
    free_finals = free_lengths and LENGTH_LEVELS in ("both", "fine")
    rel_stop = REL_STOP_FD if jacobian == "fd" else REL_STOP
    t0 = time.perf_counter()
    up = np.asarray(rig.up if up is None else up, dtype=np.float64)
    L = dict(lengths) if lengths else segment_lengths_of(start)
    Lm = L  # the lengths of the hypotheses on the rigid stage's own chains
    if free_lengths:
        # a bent body's extent along up is short of its stature: the priors and the shape
        # scale with the stature its measured chain gives where that is the larger
        H2 = chain_stature(start, L, height)
        if H2 > height:
            L = {k: v * (H2 / height) for k, v in L.items()}
            height = H2
        Lm = measured_lengths(start, L)
    # each level from the images (a coarse mask made from the fine one's is biased by the
    # double rounding: +20 % coarse energy, enough to reorder hypotheses)
    halves: dict = {}  # the half-resolution resize, shared by the two levels
    coarse = make_views(
        rig, silhouettes, LEVELS[0], inner=False, fill_holes=fill_holes,
        n_samples=COARSE_SAMPLES, halves=halves,
    )  # fmt: skip
    fine = make_views(rig, silhouettes, LEVELS[-1], fill_holes=fill_holes, halves=halves)
    if not coarse:
        raise ValueError("no silhouette to fit")
    base = BodyModel(start, L, height, up)
    rscale = estimate_radius_scale(base, fine, start["head"])
    hyps = hypotheses(start, segments, L, up, ARMS_UP_SCALES if scale_free else (1.0,))
    # the hypotheses on the rigid stage's own chains start from its measurement of them;
    # a relabelling (another head, arms up) has none, the prior stands
    measured = {h[0] for h in hyps if not h[0].startswith(("head_from", "arms_up"))}
    for name, joints in (extra_starts or {}).items():
        missing = [n for n in JOINT_NAMES if n not in joints]
        if missing:
            raise ValueError(f"extra start {name!r} lacks joints {missing}")
        hyps.append(
            (f"extra:{name}", {n: np.asarray(joints[n], dtype=np.float64) for n in JOINT_NAMES})
        )
    # another left/right labelling than the rigid stage's must win by a margin that grows
    # with the rigid stage's own left/right confidence (its anatomy rules are good; the
    # silhouettes tell left from right only by the feet and the joint limits)
    lr_conf = float((rigid_confidence or {}).get("left_right", 0.0))
    kp_costs: dict = {}

    def kp_cost(run: tuple) -> float:
        """The keypoint term's share of a run's cost (0 without keypoints)."""
        if kp is None:
            return 0.0
        key = (run[1], run[3].tobytes())
        if key not in kp_costs:
            kp_costs[key] = float(kp.cost(run[2].pose(run[3][None]).joints)[0])
        return kp_costs[key]

    def rank(run: tuple) -> float:
        name = run[1]
        k = kp_cost(run)
        if name.startswith(("head_from", "arms_up")):  # the rigid stage's chains relabelled
            return (run[0] - k) * (1.0 + ALT_MARGIN + LR_MARGIN * lr_conf * any(_lr_of(name))) + k
        return (run[0] - k) * (1.0 + LR_MARGIN * lr_conf * any(_lr_of(name))) + k

    runs = []
    iters = 0
    first = min(PRUNE_AFTER, coarse_iters) if prune else coarse_iters
    for name, J0, *factor in hyps:
        f = factor[0] if factor else 1.0
        Lf = {k: v * f for k, v in (Lm if name in measured else L).items()}
        model = BodyModel(J0, Lf, height * f, up, rscale)
        st: dict = {}
        th, cost, n = levenberg_marquardt(
            model, coarse, np.zeros(n_coarse), first, jacobian=jacobian, state=st,
            rel_stop=rel_stop, keypoints=kp,
        )  # fmt: skip
        iters += n
        runs.append((cost, name, model, th, st))
    if first < coarse_iters:
        # the hypotheses far behind after the first iterations are left there: their
        # energy only sorts them behind (they are never finished)
        best = min(rank(r) for r in runs)
        for i, (cost, name, model, th, st) in enumerate(runs):
            if st["converged"] or rank(runs[i]) > PRUNE_RATIO * best:
                continue
            th, cost, n = levenberg_marquardt(
                model, coarse, th, coarse_iters - first, st["lam"], jacobian=jacobian,
                rel_stop=rel_stop, keypoints=kp,
            )  # fmt: skip
            iters += n
            runs[i] = (cost, name, model, th, st)
    runs = [r[:4] for r in runs]
    runs.sort(key=rank)
    energies_coarse = {r[1]: r[0] for r in runs}
    finals = []
    # a runner-up far behind on the coarse level is not finished (it never wins there)
    lead = [r for r in runs[:keep] if rank(r) <= FINISH_WITHIN * rank(runs[0])]
    # a lone finalist has no rival to be ranked against: its lengths join at once (one
    # fine solve instead of a fixed-length one and the lengths' after it)
    alone = LONE_FREE and free_lengths and len(lead) == 1 and not free_finals
    for _cost, name, model, th in lead:
        if (free_finals or alone) and len(th) == N_PARAMS:  # the lengths join here
            th = np.r_[th, np.zeros(N_LENGTHS)]
        if alone:
            its = fine_iters + LENGTH_ITERS
        elif free_lengths and not free_finals:  # only ranks: the winner goes on
            its = min(fine_iters, RANK_ITERS)
        else:
            its = fine_iters
        th2, cost2, n = levenberg_marquardt(
            model, fine, th, its, jacobian=jacobian, rel_stop=rel_stop, keypoints=kp
        )
        iters += n
        finals.append((cost2, name, model, th2))
    finals.sort(key=rank)
    best_cost, best_name, model, theta = finals[0]
    ranked_cost = best_cost  # the finalists' gap is measured as they were ranked
    if free_lengths and len(theta) == N_PARAMS:
        theta, best_cost, n = levenberg_marquardt(
            model, fine, np.r_[theta, np.zeros(N_LENGTHS)], LENGTH_ITERS, jacobian=jacobian,
            rel_stop=rel_stop, keypoints=kp,
        )  # fmt: skip
        iters += n
    reseeded: dict[str, str] = {}
    if RESEED_ITERS:
        theta, best_cost, n, reseeded = _reseed_limbs(
            model, coarse, fine, theta, best_cost, up, jacobian, rel_stop, kp
        )
        iters += n
    R, n_img = residuals(model, fine, theta[None])
    n_res = max(n_img, 1)
    # the silhouettes' (and priors') part: a take flags frames by it, as without keypoints
    kp_final = kp_cost((best_cost, best_name, model, theta))
    energy = (best_cost - kp_final) / n_res
    if len(finals) > 1:
        gap = (rank(finals[1]) - rank(finals[0])) / max(ranked_cost, 1e-9)
    else:  # the coarse margin (at least FINISH_WITHIN - 1) stands for the gap
        gap = (rank(runs[1]) - rank(runs[0])) / max(runs[0][0], 1e-9) if len(runs) > 1 else 1.0
    joints = model.joints_dict(theta)
    conf = _confidence(model, fine, theta, gap, best_name, energies_coarse, rigid_confidence)
    ms = (time.perf_counter() - t0) * 1e3
    return FitResult(
        joints=joints,
        confidence=conf,
        hypothesis=best_name,
        energy=round(float(energy), 4),
        iterations=iters,
        ms=round(ms, 3),
        energies={
            **{k: round(v, 3) for k, v in energies_coarse.items()},
            "final": best_cost,
            **({"keypoints": round(kp_final, 3)} if kp is not None else {}),
        },
        theta=theta,
        model=model,
        lengths=model.lengths_at(theta),
        keypoints=len(kp) if kp is not None else 0,
        reseeded=reseeded,
    )


def _reseed_limbs(
    model: BodyModel,
    coarse: list[View],
    fine: list[View],
    theta: np.ndarray,
    cost: float,
    up: np.ndarray,
    jacobian: str,
    rel_stop: float,
    kp,
) -> tuple[np.ndarray, float, int, dict[str, str]]:
    """(theta, fine cost, iterations, the re-seeds kept: limb -> "hanging", "raised" or
    "flipped") after each arm of the fitted ``theta`` (fine cost
    ``cost``) was let hang from its shoulder and raised straight up
    (:func:`_hanging_params`), and on an upright body each bent limb (legs too) bent the
    other way (:data:`FLIP_SEEDS`), each re-seed solved for :data:`RESEED_ITERS` coarse
    iterations (dropped after the first when :data:`RESEED_PRUNE` times behind) and
    kept where its coarse cost is below the fit's; after one is kept, the whole body
    :data:`RESEED_POLISH` fine iterations on, and kept only if its fine cost is below
    ``cost`` too.

    Why: an arm near the trunk merges with it in the hull and its chain runs along the
    trunk or into a phantom; an arm raised over the head on a tilted body is taken apart
    the same way. The fit from there keeps the arm in that basin: the real capture's
    frames 23-30 (left arm hanging, fitted 320 mm off) and 39-56 (right arm raised over
    the head, fitted hanging). Per arm, not as hypotheses of the whole body: one arm's
    answer must not decide the other's, and hypotheses that differ only in an arm
    outranked dev relabellings (a MakeHuman 4-camera punch 150 -> 246 mm). After the free
    lengths, not before: on the coarse fixed-length fits a hanging arm beat MakeHuman's
    punching arm (the sheet's arm 1.4x its upper arm: the extended arm overshot the fist),
    dev MakeHuman clean 24.4 -> 31.5 mm."""
    n_out = n_outline(coarse, model)

    def cost_at(T: np.ndarray) -> float:
        R, n_img = residuals(model, coarse, T[None])
        if kp is not None:
            R = np.hstack([R, kp.residuals(model.pose(T[None]).joints)])
        return float(_costs(R, n_img, n_out)[0])

    here, start, iters = cost_at(theta), theta, 0
    kept: dict[str, str] = {}
    up = np.asarray(up, dtype=np.float64)
    J, posed = model.pose(theta[None]).joints[0], theta
    upright = _upright(J[JI["neck"]] - 0.5 * (J[JI["left_hip"]] + J[JI["right_hip"]]), up)
    for k in _RESEED_ORDER:
        name = LIMBS[k][0]
        if theta is not posed:  # a re-seed was kept: the body moved
            J, posed = model.pose(theta[None]).joints[0], theta
        seeds = []
        if name.endswith("arm"):
            for how, direction in (("hanging", up), ("raised", -up)):
                t = theta.copy()
                t[limb_slice(k)] = _hanging_params(model, theta, k, direction, J)
                seeds.append((how, t))
        if FLIP_SEEDS and upright:
            flipped = _elbow_flipped(model, theta, k, J)
            if flipped is not None:
                seeds.append(("flipped", flipped))
        for how, t in seeds:
            st: dict = {}
            t, c, n = levenberg_marquardt(
                model, coarse, t, 1, jacobian=jacobian, rel_stop=rel_stop, keypoints=kp,
                state=st,
            )  # fmt: skip
            iters += n
            if c > RESEED_PRUNE * here:
                continue
            if not st["converged"]:
                t, c, n = levenberg_marquardt(
                    model, coarse, t, RESEED_ITERS - 1, st["lam"], jacobian=jacobian,
                    rel_stop=rel_stop, keypoints=kp,
                )  # fmt: skip
                iters += n
            if c < here:
                here, theta = c, t
                kept[name] = how
    if theta is start:
        return theta, cost, iters, {}
    t, c, n = levenberg_marquardt(
        model, fine, theta, RESEED_POLISH, jacobian=jacobian, rel_stop=rel_stop,
        keypoints=kp,
    )  # fmt: skip
    return (t, c, iters + n, kept) if c < cost else (start, cost, iters + n, {})


def _lr_of(name: str) -> tuple[bool, bool]:
    """(arms swapped, legs swapped) of a hypothesis against the rigid stage's labels."""
    return (
        name.endswith(("arms_swapped", "both_swapped")),
        name.endswith(("legs_swapped", "both_swapped")),
    )


def _confidence(model, views, theta, gap, best, energies, rigid_conf) -> dict[str, Any]:
    """Per joint: how well its capsules' outlines sit on the silhouettes (mean outline
    distance, px) times the margin over the second hypothesis; left/right: the margin over
    the best hypothesis with other left/right labels."""
    from hullskel.worker.rigid.fit.energy import outline_points, projected_capsules

    pose = model.pose(np.asarray(theta)[None])
    per_caps = np.zeros(len(CAPSULES))
    for v in views:
        ua, ub, ra, rb = projected_capsules(v, model, pose)
        pts = outline_points(ua, ub, ra, rb)[0]
        per_caps += lookup_out(v, pts).mean(axis=1) / v.scale
    per_caps /= max(len(views), 1)
    g = math.tanh(5.0 * max(gap, 0.0))
    joints = {}
    for n in JOINT_NAMES:
        ds = [per_caps[i] for i, c in enumerate(CAPSULES) if n in c[2]]
        m = float(np.mean(ds)) if ds else 0.0
        joints[n] = round(float(np.clip(math.exp(-m / 4.0) * (0.6 + 0.4 * g), 0.0, 1.0)), 4)
    lr = _lr_of(best)
    others = [c for k, c in energies.items() if _lr_of(k) != lr]
    if others and energies.get(best):
        lr_gap = (min(others) - energies[best]) / max(energies[best], 1e-9)
        lr_conf = math.tanh(5.0 * max(lr_gap, 0.0))
    else:
        lr_conf = float((rigid_conf or {}).get("left_right", 0.0))
    return {"left_right": round(float(lr_conf), 4), "joints": joints}
