"""The torso point (paper section 5.1).

The centre of gravity of the volume is near the navel of an upright body but leaves
the body when the subject stoops or kicks. The paper's remedy, followed here: take the
curve-skeleton points in a neighbourhood of the centre of gravity, drop the farthest of
them, and recompute their centroid; the result is snapped onto the skeleton, because the
torso joint lies on the spine. The snap only considers the thickest skeleton points of
the neighbourhood (local volume density, :func:`box_density`): arms hanging beside the
hips and the tops of the thighs are near the centre of gravity too, but the trunk is the
thickest part of a body.
"""

from __future__ import annotations

import numpy as np


def centre_of_gravity(occupancy: np.ndarray, origin: np.ndarray, voxel_size: float) -> np.ndarray:
    """Mean world position ``(3,)`` of the occupied voxel centres (eq. of section 5.1)."""
    iz, iy, ix = np.nonzero(occupancy)
    if len(ix) == 0:
        raise ValueError("empty volume")
    idx_mean = np.array([ix.mean(), iy.mean(), iz.mean()], dtype=np.float64)
    return np.asarray(origin, dtype=np.float64) + float(voxel_size) * idx_mean


def box_density(
    occupancy: np.ndarray, origin: np.ndarray, voxel_size: float, points: np.ndarray, half: float
) -> np.ndarray:
    """Occupied share ``(N,)`` of the cube of half-side ``half`` (world) around each point.

    One summed-area table of the volume answers every cube in O(1).
    """
    occ = np.asarray(occupancy, dtype=bool)
    ijk = np.rint((np.asarray(points) - origin) / voxel_size).astype(np.int64)[:, ::-1]  # z y x
    h = max(int(round(half / voxel_size)), 1)
    shape = np.array(occ.shape)
    if len(ijk) == 0:
        return np.zeros(0)
    # The table covers only the cubes' bounding box (one in-place pass per axis).
    b0 = np.clip(ijk.min(axis=0) - h, 0, shape)
    b1 = np.clip(ijk.max(axis=0) + h + 1, 0, shape)
    sub = occ[b0[0] : b1[0], b0[1] : b1[1], b0[2] : b1[2]]
    sat = np.zeros(tuple(s + 1 for s in sub.shape), dtype=np.int32)
    core = sat[1:, 1:, 1:]
    np.cumsum(sub, axis=0, dtype=np.int32, out=core)
    np.cumsum(core, axis=1, out=core)
    np.cumsum(core, axis=2, out=core)
    lo = np.clip(ijk - h, b0, b1) - b0
    hi = np.clip(ijk + h + 1, b0, b1) - b0
    z0, y0, x0 = lo.T
    z1, y1, x1 = hi.T
    total = (
        sat[z1, y1, x1]
        - sat[z0, y1, x1]
        - sat[z1, y0, x1]
        - sat[z1, y1, x0]
        + sat[z0, y0, x1]
        + sat[z0, y1, x0]
        + sat[z1, y0, x0]
        - sat[z0, y0, x0]
    )
    return total / float((2 * h + 1) ** 3)


def torso_point(
    points: np.ndarray,
    cog: np.ndarray,
    radius: float,
    keep: float = 0.6,
    rounds: int = 2,
    density: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """Refined torso point near ``cog`` among skeleton ``points`` (N, 3), world units.

    ``radius`` is the neighbourhood radius (a fraction of the subject's height); when no
    point lies that close (the centre of gravity has left the body) the nearest points are
    used instead. Each round keeps the ``keep`` share of points closest to the current
    centre and recomputes their centroid. Returns the centroid snapped to the nearest
    skeleton point and that point's index; with ``density`` (N,) (see
    :func:`box_density`) only points of the neighbourhood at least 85 % as dense as its
    densest point are snapped to.
    """
    pts = np.asarray(points, dtype=np.float64)
    d = np.linalg.norm(pts - cog, axis=1)
    sel = np.flatnonzero(d < radius)
    min_count = max(8, int(0.02 * len(pts)))
    if len(sel) < min_count:
        sel = np.argsort(d, kind="stable")[: min(len(pts), min_count)]
    centre = pts[sel].mean(axis=0)
    for _ in range(rounds):
        ds = np.linalg.norm(pts[sel] - centre, axis=1)
        n_keep = max(1, int(np.ceil(keep * len(sel))))
        sel = sel[np.argsort(ds, kind="stable")[:n_keep]]
        centre = pts[sel].mean(axis=0)
    near = np.flatnonzero(np.linalg.norm(pts - cog, axis=1) < max(radius, d[sel].max()))
    if density is not None and len(near):
        dens = np.asarray(density)[near]
        near = near[dens >= 0.85 * dens.max()]
    if len(near) == 0:
        near = np.arange(len(pts))
    i = int(near[np.argmin(np.linalg.norm(pts[near] - centre, axis=1))])
    return pts[i].copy(), i


def surface_distance(
    occupancy: np.ndarray, origin: np.ndarray, voxel_size: float, points: np.ndarray
) -> np.ndarray:
    """Distance ``(N,)`` (world) from each point to the nearest boundary voxel of the volume.

    On curve-skeleton points this is the local thickness (the inscribed radius): about
    0.06 H in the trunk, 0.03 H in the head, 0.01-0.02 H in hands and feet. Boundary voxels
    are the occupied ones with an empty 6-neighbour (the grid's own faces count as empty);
    one k-d tree of them answers every point, far cheaper than a distance transform of the
    whole grid.
    """
    occ = np.asarray(occupancy, dtype=bool)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pad = np.pad(occ, 1)
    inner = (
        pad[2:, 1:-1, 1:-1]
        & pad[:-2, 1:-1, 1:-1]
        & pad[1:-1, 2:, 1:-1]
        & pad[1:-1, :-2, 1:-1]
        & pad[1:-1, 1:-1, 2:]
        & pad[1:-1, 1:-1, :-2]
    )
    iz, iy, ix = np.nonzero(occ & ~inner)
    if len(ix) == 0 or len(pts) == 0:
        return np.zeros(len(pts))
    from scipy.spatial import cKDTree

    tree = cKDTree(np.column_stack([ix, iy, iz]).astype(np.float64))
    d, _ = tree.query((pts - np.asarray(origin, dtype=np.float64)) / voxel_size, k=1)
    return np.asarray(d, dtype=np.float64) * float(voxel_size)


#: Skeleton points at least this share of the thickest one's thickness make up the trunk
#: core (:func:`trunk_axis`): the trunk is ~0.06 H thick, a thigh's top 0.045 H, a head
#: 0.03 H (dev frames of both body families: the core's axis is within 22 deg of the true
#: torso-to-neck line in every pose, upright, crawling, rolling or upside down).
TRUNK_CORE_SHARE = 0.6


def trunk_axis(points: np.ndarray, thickness: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre ``(3,)`` and unit long axis ``(3,)`` (sign arbitrary) of the trunk.

    The trunk is the thickest part of a body whatever its pose: the principal axis of the
    skeleton points whose ``thickness`` (:func:`surface_distance`) is at least
    :data:`TRUNK_CORE_SHARE` of the largest is the trunk's line, pelvis to chest or back.

    Parameters
    ----------
    points : (N, 3) float
        Curve-skeleton points, world units.
    thickness : (N,) float
        Their distance to the volume's surface, world units.

    Returns
    -------
    centre, axis : (3,) float
        The core's centroid (world) and its principal direction; a zero axis when the core
        has fewer than three points.
    """
    pts = np.asarray(points, dtype=np.float64)
    th = np.asarray(thickness, dtype=np.float64)
    if len(pts) == 0:
        return np.zeros(3), np.zeros(3)
    core = pts[th >= TRUNK_CORE_SHARE * th.max()]
    centre = core.mean(axis=0)
    if len(core) < 3:
        return centre, np.zeros(3)
    c = core - centre
    _, v = np.linalg.eigh(c.T @ c)
    return centre, v[:, 2].copy()
