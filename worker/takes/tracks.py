"""Joint tracks of a take (a sequence of frames): left/right consistency over the whole take,
frames not to trust flagged and bridged, held segment lengths and zero-phase Butterworth
smoothing (:func:`take_tracks` runs them in order, as ``GET /v1/takes/{id}/tracks`` does).

Input everywhere is ``(F, 15, 3)`` float in ``JOINT_NAMES`` order (API.md), rig units,
NaN where a frame or a joint is missing (a failed job).  Nothing here needs the hulls:
it works on the per-frame Results, so a take can be re-filtered at any time.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from hullskel.worker.io.export import JOINT_NAMES
from hullskel.worker.joint_set import SEGMENTS

_IDX = {n: i for i, n in enumerate(JOINT_NAMES)}
LEG_PAIRS = tuple((_IDX[f"left_{j}"], _IDX[f"right_{j}"]) for j in ("hip", "knee", "ankle"))
ARM_PAIRS = tuple((_IDX[f"left_{j}"], _IDX[f"right_{j}"]) for j in ("shoulder", "elbow", "wrist"))
DEFAULT_CUTOFF_HZ = 6.0  # Pose2Sim's and FreeMoCap's default
DEFAULT_ORDER = 4


def _swap(frame: np.ndarray, pairs: tuple[tuple[int, int], ...]) -> np.ndarray:
    out = frame.copy()
    for a, b in pairs:
        out[[a, b]] = frame[[b, a]]
    return out


# A frame's own left/right labelling counts, in the DP below, as this fraction of the chain's
# left-right separation (summed over its three joints).  Small: a real body never swaps its
# legs, so a clear jump between frames is a mislabelling and the frames' labels only decide
# which side of it is wrong; they decide alone where continuity says nothing (a garbled
# frame, the legs passing each other).  0.1-0.25 all gave 100% on the real capture; 0.5 began
# to let runs of mislabelled frames through.
LR_VOTE = 0.25
# Per joint, a frame-to-frame distance counts at most this many times the pair's median
# left-right separation, so a frame whose whole pose is wrong costs the same under both
# labellings and breaks the chain instead of steering it.
LR_CAP = 1.0


def _chain_swaps(P: np.ndarray, pairs: tuple[tuple[int, int], ...], w: np.ndarray) -> np.ndarray:
    """Which frames to relabel for one chain: the least-cost labelling over the whole take.

    A two-state chain (keep or swap each frame), solved exactly by dynamic programming
    (Viterbi): each frame pays ``w * LR_VOTE * separation`` for swapping its own labels,
    and each pair of consecutive present frames pays the capped distances between their
    chain joints under the two frames' labellings.
    """
    left = [a for a, _ in pairs]
    right = [b for _, b in pairs]
    X = P[:, left + right]
    Xs = P[:, right + left]
    sep = np.linalg.norm(P[:, left] - P[:, right], axis=2)  # (F, 3)
    swaps = np.zeros(len(P), bool)
    present = np.flatnonzero(np.isfinite(X).all(axis=2).any(axis=1))
    if len(present) < 2 or not np.isfinite(sep).any():
        return swaps
    per_pair = np.array(
        [np.median(c[np.isfinite(c)]) if np.isfinite(c).any() else np.nan for c in sep.T]
    )
    per_pair = np.where(np.isfinite(per_pair), per_pair, np.nanmedian(per_pair))
    cap = LR_CAP * np.concatenate([per_pair, per_pair])
    vote = LR_VOTE * float(per_pair.sum())

    prev, cur = present[:-1], present[1:]

    def cost(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.nansum(np.minimum(np.linalg.norm(a - b, axis=2), cap), axis=1)

    same, cross = cost(X[cur], X[prev]).tolist(), cost(Xs[cur], X[prev]).tolist()
    votes = (w[present] * vote).tolist()
    # Viterbi over (keep, swap); ties keep the frame's labels.  Scalars, not arrays: the
    # loop runs once a frame and is most of a long take's read.
    keep, swap = 0.0, votes[0]
    from_swap = np.zeros((len(cur), 2), bool)  # [i, state]: the frame before was swapped
    for i in range(len(cur)):
        k_from_k, k_from_s = keep + same[i], swap + cross[i]
        s_from_k, s_from_s = keep + cross[i], swap + same[i]
        from_swap[i] = (k_from_s < k_from_k, s_from_s < s_from_k)
        keep = min(k_from_k, k_from_s)
        swap = min(s_from_k, s_from_s) + votes[i + 1]
    state = bool(swap < keep)
    states = [state]
    for i in range(len(cur) - 1, -1, -1):
        state = bool(from_swap[i, int(state)])
        states.append(state)
    swaps[present] = states[::-1]
    return swaps


def consistent_left_right(
    P: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Relabel left/right so the take's frames agree with each other.

    A single frame's left/right comes from the subject's facing, which is ambiguous for
    some poses; across frames the body moves little and never swaps its legs, so of all
    labellings of the take the right one keeps each chain's joints near the same chain's
    in the frames around it.  For the legs and for the arms independently each frame
    keeps or swaps its labels; the choice over the whole take is the one of least cost
    (:func:`_chain_swaps`, exact by dynamic programming): consecutive frames pay the
    distance between their chain joints, each capped (``LR_CAP``) so that a frame whose
    pose is wrong altogether cannot steer its neighbours, and a frame pays for going
    against its own labels in proportion to its weight.  So a run of frames that agree
    with each other wears the labels most of its frames (by weight) gave it, and one
    mislabelled frame, first or not, does not relabel the frames after it (the greedy
    frame-to-previous rule this replaces carried a wrong first frame through 14 frames
    of the real capture and then flipped the take by majority: 86% left/right).

    Parameters
    ----------
    P : (F, 15, 3) float, rig units; NaN = missing.
    weights : (F,) float >= 0, optional: how much each frame's own labelling counts
        (1 when omitted; e.g. less for a frame flagged by :func:`flag_frames`).

    Returns
    -------
    Q : (F, 15, 3) float, ``P`` relabelled.
    swaps : (F, 2) bool, ``[legs swapped, arms swapped]`` per frame.
    """
    P = np.asarray(P, dtype=np.float64)
    w = np.ones(len(P)) if weights is None else np.nan_to_num(np.asarray(weights, float), nan=0.0)
    w = np.clip(w, 0.0, None)
    Q = P.copy()
    swaps = np.zeros((len(P), 2), bool)
    for k, pairs in enumerate((LEG_PAIRS, ARM_PAIRS)):
        swaps[:, k] = _chain_swaps(P, pairs, w)
        for f in np.flatnonzero(swaps[:, k]):
            Q[f] = _swap(Q[f], pairs)
    return Q, swaps


# A frame whose fit energy (the result's ``fit.energy``) is above this many times the take's
# median is flagged.  Good frames' energies vary with the pose: in the dev split's hard takes
# (bench/take_accuracy.py --split dev, 60 and 15 fps) frames within 60 mm of the truth reach
# 1.53x the take's median at p90 and 2.56x at p99, so 1.5 flagged (and bridged, worse than
# their own joints) one good frame in ten: 2.0 took those takes from 40.4 / 37.7 mm to 37.2 /
# 33.4.  On the real capture every frame of today's fit is within 1.29x (nothing flagged at
# 1.5 or 2.0); an older fit's wrong frames there sat at 1.5-2.5x.
ENERGY_RATIO = 2.0
# A frame whose joints are, by their median over the 15, further than this share of the
# subject's size (:func:`body_size`) from the median of its neighbours is flagged.
DISAGREE_FRACTION = 0.1
NEIGHBOURS_S = 0.1  # seconds each side that a frame is compared with (at least one frame)
MAX_NEIGHBOURS = 8  # ... and at most this many frames (the stack is 2k copies of the take)
MAX_BRIDGE_S = 0.25  # the longest run of flagged frames replaced from the frames around it
FLAGGED_VOTE = 0.1  # the weight of a flagged frame's own left/right labelling


def body_size(P: np.ndarray) -> float:
    """The subject's size: the median over frames of torso-neck-head plus a leg.

    Parameters
    ----------
    P : (F, 15, 3) float, rig units; NaN = missing.

    Returns
    -------
    float, rig units; NaN when no frame has the joints.
    """
    P = np.asarray(P, dtype=np.float64).reshape(-1, len(JOINT_NAMES), 3)

    def d(a: str, b: str) -> np.ndarray:
        return np.linalg.norm(P[:, _IDX[a]] - P[:, _IDX[b]], axis=1)

    leg = 0.5 * sum(
        d(f"{s}_hip", f"{s}_knee") + d(f"{s}_knee", f"{s}_ankle") for s in ("left", "right")
    )
    size = d("torso", "neck") + d("neck", "head") + leg
    size = size[np.isfinite(size)]
    return float(np.median(size)) if size.size else math.nan


def _energy_flags(present: np.ndarray, energies: np.ndarray | None) -> np.ndarray:
    """(F,) bool: present frames whose fit energy is above ``ENERGY_RATIO`` times the median
    of the present frames' (none flagged with fewer than 3 energies to take it from)."""
    out = np.zeros(len(present), bool)
    if energies is None:
        return out
    e = np.asarray(energies, dtype=np.float64)
    ok = present & np.isfinite(e)
    if ok.sum() >= 3:
        out[ok & (e > ENERGY_RATIO * np.median(e[ok]))] = True
    return out


def flag_frames(
    P: np.ndarray, fps: float, energies: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Frames not to trust: fit energy far above the take's, or a pose far from its neighbours'.

    A single frame's fit can settle on a wrong pose whose energy is well above what the
    take's other frames reach (FIT.md "Takes"); and whatever the fit says, a body does
    not jump.  Such a frame is flagged rather than believed: the take gives its own
    labelling less weight, leaves it out of the filter and replaces it from the frames
    around it (:func:`take_tracks`).

    Parameters
    ----------
    P : (F, 15, 3) float, rig units, left/right already consistent; NaN = missing.
    fps : float, frames per second (how many frames :data:`NEIGHBOURS_S` is).
    energies : (F,) float, optional: each frame's fit energy (NaN: none, e.g. no fit).

    Returns
    -------
    flagged : (F,) bool, a present frame that is not to be trusted.
    why : (F,) ``<U8``, ``"energy"``, ``"jump"`` or ``""``.
    """
    P = np.asarray(P, dtype=np.float64)
    n = len(P)
    present = np.isfinite(P).all(axis=2).any(axis=1)
    why = np.where(_energy_flags(present, energies), "energy", "").astype("<U8")
    size = body_size(P[present & (why == "")]) if present.any() else math.nan
    if math.isfinite(size) and size > 0 and n > 2:
        k = min(MAX_NEIGHBOURS, max(1, int(round(NEIGHBOURS_S * fps))))
        trusted = present & (why == "")
        # each frame's trusted neighbours within k frames, stacked: (2k, F, 15, 3), NaN
        # where a neighbour is missing, flagged or past either end
        held = np.where(trusted[:, None, None], P, np.nan)
        pad = np.full((k, *P.shape[1:]), np.nan)
        padded = np.concatenate([pad, held, pad])
        shifts = [s for s in range(-k, k + 1) if s]
        nb = np.stack([padded[k + s : k + s + n] for s in shifts])
        count = np.isfinite(nb[..., 0]).sum(axis=0)  # (F, 15)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices: no neighbours
            ref = np.nanmedian(nb, axis=0)
            dev = np.linalg.norm(P - ref, axis=2)
            dev = np.where(count >= 2, dev, np.nan)
            jump = np.nanmedian(dev, axis=1) > DISAGREE_FRACTION * size
        why[trusted & jump] = "jump"
    return why != "", why


def bridge_frames(
    P: np.ndarray, flagged: np.ndarray, fps: float, max_s: float = MAX_BRIDGE_S
) -> tuple[np.ndarray, np.ndarray]:
    """Flagged frames replaced by the straight line between the trusted frames around them.

    Only a run of flagged (or missing) frames no longer than ``max_s`` with a trusted
    frame on each side is bridged; a run at either end of the take (the first frame has
    no previous pose to start its fit from, and is the one most often wrong) takes the
    pose of the trusted frame next to it when it is within ``max_s`` of it.  The others
    keep their own joints (still flagged).

    Parameters
    ----------
    P : (F, 15, 3) float, rig units; NaN = missing.
    flagged : (F,) bool.
    fps : float, frames per second.
    max_s : float, seconds.

    Returns
    -------
    Q : (F, 15, 3) float, ``P`` with the bridged frames replaced.
    bridged : (F,) bool, the frames replaced.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = P.copy()
    flagged = np.asarray(flagged, bool)
    present = np.isfinite(P).all(axis=2).any(axis=1)
    trusted = np.flatnonzero(present & ~flagged)
    bridged = np.zeros(len(P), bool)
    longest = max_s * fps + 1  # frames from one trusted frame to the next
    for a, b in zip(trusted[:-1], trusted[1:], strict=True):
        inside = np.arange(a + 1, b)
        inside = inside[flagged[inside] & present[inside]]
        if not inside.size or b - a > longest:
            continue
        t = ((inside - a) / (b - a))[:, None, None]
        Q[inside] = (1 - t) * P[a] + t * P[b]
        bridged[inside] = True
    if trusted.size:
        ends = (
            (np.arange(trusted[0]), trusted[0]),
            (np.arange(trusted[-1] + 1, len(P)), trusted[-1]),
        )
        for run, near in ends:
            run = run[flagged[run] & present[run]]
            if run.size and np.abs(run - near).max() <= max_s * fps:
                Q[run] = P[near]
                bridged[run] = True
    return Q, bridged


@dataclass
class TakeTracks:
    """A take's joint tracks and what was done to each frame (:func:`take_tracks`)."""

    joints: np.ndarray  # (F, 15, 3) float, rig units; NaN = missing
    swaps: np.ndarray  # (F, 2) bool, [legs, arms] relabelled
    flagged: np.ndarray  # (F,) bool, not trusted (low confidence)
    why: np.ndarray  # (F,) str, "energy", "jump" or ""
    bridged: np.ndarray  # (F,) bool, replaced from the trusted frames around it


def take_tracks(
    P: np.ndarray,
    fps: float,
    energies: np.ndarray | None = None,
    filter: dict | None = None,
    consistent: bool = True,
    smooth: bool = True,
) -> TakeTracks:
    """A take's frames as its tracks: left/right, flagged frames, bridging, the filter.

    The order matters: left/right first (a mislabelled frame looks like a jump), with
    the frames whose fit energy is far off counting for little; then frames flagged
    (:func:`flag_frames`) are bridged from their trusted neighbours
    (:func:`bridge_frames`), so that the filter never spreads a wrong frame into the
    frames around it; then the Butterworth filter over the trusted and bridged frames.
    A flagged frame that could not be bridged keeps its own joints, unfiltered.

    Parameters
    ----------
    P : (F, 15, 3) float, rig units; NaN = missing.
    fps : float, frames per second.
    energies : (F,) float, optional: each frame's fit energy (NaN where none).
    filter : dict, optional: ``{"cutoff_hz", "order"}`` of :func:`butterworth_filter`;
        None: no filter.
    consistent : bool, False leaves left/right as the frames gave them.
    smooth : bool, False: no bridging and no filter (each frame keeps its own joints;
        the flags are still given).

    Returns
    -------
    TakeTracks.
    """
    P = np.asarray(P, dtype=np.float64)
    n = len(P)
    swaps = np.zeros((n, 2), bool)
    if consistent:
        # by energy only: before the labels are right, a mislabelled frame looks like a jump
        off = _energy_flags(np.isfinite(P).all(axis=2).any(axis=1), energies)
        P, swaps = consistent_left_right(P, np.where(off, FLAGGED_VOTE, 1.0))
    flagged, why = flag_frames(P, fps, energies)
    if not smooth:
        return TakeTracks(P, swaps, flagged, why, np.zeros(n, bool))
    Q, bridged = bridge_frames(P, flagged, fps)
    if filter:
        kept = flagged & ~bridged
        low = np.where(kept[:, None, None], np.nan, Q)
        low = butterworth_filter(low, fps, filter["cutoff_hz"], filter["order"])
        Q = np.where(kept[:, None, None], Q, low)
    return TakeTracks(Q, swaps, flagged, why, bridged)


def segment_lengths(P: np.ndarray) -> dict[str, float]:
    """Median segment lengths (``params.subject.segment_lengths`` names) over frames.

    Parameters
    ----------
    P : (F, 15, 3) float, rig units; NaN joints are skipped.

    Returns
    -------
    dict segment name -> length in rig units; a segment never seen is left out.
    """
    P = np.asarray(P, dtype=np.float64).reshape(-1, len(JOINT_NAMES), 3)
    out: dict[str, float] = {}
    for name, pairs in SEGMENTS.items():
        d = np.concatenate(
            [np.linalg.norm(P[:, _IDX[a]] - P[:, _IDX[b]], axis=1) for a, b in pairs]
        )
        d = d[np.isfinite(d) & (d > 0)]
        if d.size:
            out[name] = float(np.median(d))
    return out


def held_lengths(
    P: np.ndarray, fitted: list[dict | None] | None = None, energies: np.ndarray | None = None
) -> tuple[dict[str, float], np.ndarray]:
    """Segment lengths to hold over a take: medians over its trusted frames.

    A frame's own lengths are its fit's (the result's ``fit.lengths``, the lengths the
    fit settled on) where it gives them, else measured on its joints; frames whose fit
    energy is far above the others' (``ENERGY_RATIO``) are left out, unless that leaves
    none.

    Parameters
    ----------
    P : (F, 15, 3) float, rig units; NaN = missing.
    fitted : F dicts (or None) of segment name -> length, rig units, optional.
    energies : (F,) float, optional: each frame's fit energy (NaN where none).

    Returns
    -------
    lengths : dict segment name -> length, rig units; a segment never seen is left out.
    used : (F,) bool, the frames the medians are over.
    """
    P = np.asarray(P, dtype=np.float64).reshape(-1, len(JOINT_NAMES), 3)
    present = np.isfinite(P).all(axis=2).any(axis=1)
    used = present & ~_energy_flags(present, energies)
    if not used.any():
        used = present
    per_frame = []
    for f in np.flatnonzero(used):
        own = segment_lengths(P[f : f + 1])
        given = (fitted[f] if fitted is not None else None) or {}
        for name in SEGMENTS:
            v = given.get(name)
            if (
                not isinstance(v, bool)
                and isinstance(v, (int, float))
                and math.isfinite(v)
                and v > 0
            ):
                own[name] = float(v)
        per_frame.append(own)
    lengths = {}
    for name in SEGMENTS:
        values = [fr[name] for fr in per_frame if name in fr]
        if values:
            lengths[name] = float(np.median(values))
    return lengths, used


def butterworth_filter(
    P: np.ndarray, fps: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ, order: int = DEFAULT_ORDER
) -> np.ndarray:
    """Zero-phase low-pass Butterworth filter of each joint coordinate over time.

    As Pose2Sim does it, ``order`` is the order of the whole zero-phase filter: a
    Butterworth of order ``order / 2`` runs forwards and backwards (``filtfilt``), so
    there is no lag and the magnitude response is the square of the one-way filter.
    Gaps (NaN) are not bridged: each run of consecutive valid samples is filtered on its
    own and the gaps stay NaN.  A run shorter than ``filtfilt``'s edge padding is filtered
    with the padding it can afford; a run of fewer than 4 samples is left as it is.

    Parameters
    ----------
    P : (F, 15, 3) float (or any (F, ...) array), rig units; NaN = missing.
    fps : float, frames per second (> 2 * ``cutoff_hz``).
    cutoff_hz : float, -3 dB frequency of the zero-phase filter's one-way half.
    order : int, even, >= 2.

    Returns
    -------
    (F, ...) float, filtered ``P``.
    """
    from scipy.signal import butter, filtfilt

    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    nyquist = fps / 2
    if not (math.isfinite(cutoff_hz) and 0 < cutoff_hz < nyquist):
        raise ValueError(
            f"cutoff_hz must be in (0, {nyquist:g}) for {fps:g} fps, got {cutoff_hz!r}"
        )
    if order < 2 or order % 2:
        raise ValueError(f"order must be an even integer >= 2, got {order!r}")
    b, a = butter(order // 2, cutoff_hz / nyquist, btype="low")
    P = np.asarray(P, dtype=np.float64)
    out = P.copy()
    flat = out.reshape(len(P), -1)
    default_pad = 3 * max(len(a), len(b))
    for c in range(flat.shape[1]):
        x = flat[:, c]
        ok = np.isfinite(x)
        if not ok.any():
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            n = stop - start
            if n < 4:
                continue
            flat[start:stop, c] = filtfilt(b, a, x[start:stop], padlen=min(default_pad, n - 1))
    return out
