"""Joint positions on the segmented skeleton (paper section 5.3) and left/right labels.

- Segment lengths are the subject's (``params.subject.segment_lengths``, the paper's
  setting) or estimated from the stature with anthropometric ratios
  (:data:`hullskel.worker.rigid.priors.LENGTH_RATIOS`, re-exported here).
- Each joint is found by Euclidean stepping: walk along the limb path from the previous
  joint until the straight-line distance equals the segment's length, interpolating
  linearly between the two bracketing points (:func:`step_along`).
- Eq. 5 (:func:`arm_correction`) is the paper's shoulder fix; the rigid stage now puts
  the shoulders beside the neck along the chest's lateral line (:func:`chest_lateral`),
  which also serves the hips and the left/right decision.
- Left and right come from anatomy: toes point forward (:func:`foot_direction`); the
  subject's left is ``axis x forward`` with ``axis`` the body's long axis pointing to
  the head.

All lengths are world units.
"""

from __future__ import annotations

import numpy as np
from hullskel.worker.rigid.limbs import arc_length

# The priors live in one module that cites the sheet; these names stay importable here.
from hullskel.worker.rigid.priors import LENGTH_RATIOS, segment_lengths
from numba import njit

SEGMENT_NAMES = tuple(LENGTH_RATIOS)  # params.subject.segment_lengths, API.md's order

__all__ = [
    "LENGTH_RATIOS",
    "SEGMENT_NAMES",
    "arm_correction",
    "chest_lateral",
    "foot_direction",
    "segment_lengths",
    "step_along",
]


def step_along(
    path: np.ndarray, origin: np.ndarray, length: float, start: int = 0
) -> tuple[np.ndarray, int, bool]:
    """First point of ``path`` (M, 3), from segment ``start`` on, at Euclidean distance
    ``length`` from ``origin``, linearly interpolated between the bracketing points.

    Returns ``(point, segment index, reached)``; when the path ends first the last point
    is returned with ``reached = False``.
    """
    p = np.asarray(path, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64)
    if len(p) == 0:
        return o.copy(), 0, False
    d = np.linalg.norm(p - o, axis=1)
    start = max(0, min(int(start), len(p) - 1))
    beyond = np.flatnonzero(d[start:] >= length)
    if len(beyond) == 0:
        return p[-1].copy(), len(p) - 1, False
    k = start + int(beyond[0])
    if k == 0:
        return p[0].copy(), 0, True
    a, b = p[k - 1], p[k]
    # Solve |a + t (b - a) - o| = length for t in [0, 1] (the root past a).
    u = b - a
    w = a - o
    qa = float(u @ u)
    qb = 2.0 * float(u @ w)
    qc = float(w @ w) - length * length
    if qa <= 0:
        return b.copy(), k, True
    disc = max(qb * qb - 4 * qa * qc, 0.0)
    t = (-qb + np.sqrt(disc)) / (2 * qa)
    t = float(np.clip(t, 0.0, 1.0))
    return a + t * u, k - 1, True


def arm_correction(arm: np.ndarray, neck: np.ndarray) -> np.ndarray:
    """Eq. 5: move arm points ``(M, 3)`` (junction J first) by ``(1 - l_i / L) * JN``.

    The junction moves onto the neck, the wrist end stays where it is.
    """
    arm = np.asarray(arm, dtype=np.float64)
    if len(arm) < 2:
        return arm.copy()
    s = arc_length(arm)
    total = s[-1]
    if total <= 0:
        return arm.copy()
    jn = np.asarray(neck, dtype=np.float64) - arm[0]
    return arm + (1.0 - s / total)[:, None] * jn[None, :]


def foot_direction(
    occupancy: np.ndarray,
    origin: np.ndarray,
    voxel_size: float,
    ankle: np.ndarray,
    knee: np.ndarray,
    radius: float,
    lateral: np.ndarray | None = None,
    half_width: float = 0.0,
) -> np.ndarray:
    """Offset ``(3,)`` of the foot's voxels from the shank axis (points to the toes).

    The foot is the hull beyond the ankle along the shank (knee -> ankle) within
    ``radius`` of the ankle (and, given the body's ``lateral`` direction, within
    ``half_width`` of the ankle across it); its centroid, with the shank component
    removed, points forward because the foot reaches further forward than back.
    """
    axis = ankle - knee
    n = np.linalg.norm(axis)
    if n <= 0:
        return np.zeros(3)
    axis = axis / n
    pts = _voxels_near(occupancy, origin, voxel_size, ankle, radius)
    if len(pts) == 0:
        return np.zeros(3)
    rel = pts - ankle
    along = rel @ axis
    keep = (along > -0.25 * radius) & (np.linalg.norm(rel, axis=1) < radius)
    if lateral is not None and half_width > 0:  # a foot is narrow; a shadow blob is not
        keep &= np.abs(rel @ lateral) < half_width
    if keep.sum() < 3:
        return np.zeros(3)
    c = rel[keep].mean(axis=0)
    return c - (c @ axis) * axis


@njit(cache=True)
def _box_voxels(occ, lo, hi, origin, voxel_size):
    """World centres ``(K, 3)`` of the occupied voxels of ``occ[lo[2]:hi[2], lo[1]:hi[1],
    lo[0]:hi[0]]`` (x, y, z bounds), in C order: ``origin + voxel_size * (x, y, z)``
    element by element, as numpy computes it from ``np.nonzero``."""
    count = 0
    for z in range(lo[2], hi[2]):
        for y in range(lo[1], hi[1]):
            for x in range(lo[0], hi[0]):
                if occ[z, y, x]:
                    count += 1
    out = np.empty((count, 3), np.float64)
    k = 0
    for z in range(lo[2], hi[2]):
        for y in range(lo[1], hi[1]):
            for x in range(lo[0], hi[0]):
                if occ[z, y, x]:
                    out[k, 0] = origin[0] + voxel_size * np.float64(x)
                    out[k, 1] = origin[1] + voxel_size * np.float64(y)
                    out[k, 2] = origin[2] + voxel_size * np.float64(z)
                    k += 1
    return out


def _voxels_near(
    occupancy: np.ndarray, origin: np.ndarray, voxel_size: float, centre: np.ndarray, radius: float
) -> np.ndarray:
    """World centres ``(K, 3)`` of the occupied voxels in the cube of half-side ``radius``.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
        The volume.
    origin : (3,) float
        World centre of voxel [0, 0, 0].
    voxel_size : float
        Voxel size, world units.
    centre : (3,) float
        The cube's centre, world units.
    radius : float
        The cube's half-side, world units.

    Returns
    -------
    (K, 3) float
        World coordinates, in C order of the grid (z slowest).
    """
    lo = np.floor((centre - radius - origin) / voxel_size).astype(int)
    hi = np.ceil((centre + radius - origin) / voxel_size).astype(int) + 1
    shape = np.array(occupancy.shape[::-1])  # (nx, ny, nz)
    lo = np.clip(lo, 0, shape)
    hi = np.clip(hi, 0, shape)
    return _box_voxels(
        np.ascontiguousarray(occupancy, dtype=np.bool_),
        lo.astype(np.int64),
        hi.astype(np.int64),
        np.asarray(origin, dtype=np.float64),
        float(voxel_size),
    )


def chest_lateral(
    occupancy: np.ndarray,
    origin: np.ndarray,
    voxel_size: float,
    neck: np.ndarray,
    axis: np.ndarray,
    height: float,
) -> tuple[np.ndarray, float]:
    """Lateral direction of the chest ``(3,)`` (unit, across ``axis``, sign arbitrary) and
    the cross-section's width / depth ratio (1 = round, no information).

    The chest is wider than deep: the principal axis of the hull's cross-section a little
    below the neck (between 0.05 H and 0.13 H, within 0.12 H of the spine axis, so that
    arms held away from the body do not count) is the shoulder line.
    """
    pts = _voxels_near(occupancy, origin, voxel_size, neck - 0.09 * height * axis, 0.14 * height)
    if len(pts) < 10:
        return np.zeros(3), 1.0
    rel = pts - neck
    along = rel @ axis
    radial = rel - along[:, None] * axis[None, :]
    keep = (
        (along > -0.13 * height)
        & (along < -0.05 * height)
        & (np.einsum("ij,ij->i", radial, radial) < (0.12 * height) ** 2)
    )
    if keep.sum() < 10:
        return np.zeros(3), 1.0
    r = radial[keep] - radial[keep].mean(axis=0)
    w, v = np.linalg.eigh(r.T @ r)
    ratio = float(np.sqrt(w[2] / max(w[1], 1e-12)))
    lat = v[:, 2] - (v[:, 2] @ axis) * axis
    n = float(np.linalg.norm(lat))
    return (lat / n if n > 0 else np.zeros(3)), ratio
