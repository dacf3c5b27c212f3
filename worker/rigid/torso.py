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

import math

import numpy as np
from numba import njit


def centre_of_gravity(occupancy: np.ndarray, origin: np.ndarray, voxel_size: float) -> np.ndarray:
    """Mean world position ``(3,)`` of the occupied voxel centres (eq. of section 5.1)."""
    iz, iy, ix = np.nonzero(occupancy)
    if len(ix) == 0:
        raise ValueError("empty volume")
    idx_mean = np.array([ix.mean(), iy.mean(), iz.mean()], dtype=np.float64)
    return np.asarray(origin, dtype=np.float64) + float(voxel_size) * idx_mean


@njit(cache=True)
def _summed_area(occ):
    """Summed-area table ``(nz + 1, ny + 1, nx + 1)`` int32 of a bool volume, one pass.

    ``sat[z, y, x]`` is the number of occupied voxels in ``occ[:z, :y, :x]``; the cumulative
    sums are exact integers, so any summation order gives the table three numpy cumsums do.
    """
    nz, ny, nx = occ.shape
    sat = np.zeros((nz + 1, ny + 1, nx + 1), np.int32)
    for z in range(nz):
        for y in range(ny):
            row = 0
            for x in range(nx):
                if occ[z, y, x]:
                    row += 1
                sat[z + 1, y + 1, x + 1] = (
                    row + sat[z, y + 1, x + 1] + sat[z + 1, y, x + 1] - sat[z, y, x + 1]
                )
    return sat


def summed_area_table(occupancy: np.ndarray) -> np.ndarray:
    """The volume's summed-area table for :func:`box_density` (several calls share one).

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
        The volume.

    Returns
    -------
    (nz + 1, ny + 1, nx + 1) int32
        Occupied voxel counts of every corner box ``[:z, :y, :x]``.
    """
    return _summed_area(np.ascontiguousarray(occupancy, dtype=np.bool_))


def box_density(
    occupancy: np.ndarray,
    origin: np.ndarray,
    voxel_size: float,
    points: np.ndarray,
    half: float,
    table: np.ndarray | None = None,
) -> np.ndarray:
    """Occupied share ``(N,)`` of the cube of half-side ``half`` (world) around each point.

    One summed-area table of the volume answers every cube in O(1); ``table``
    (:func:`summed_area_table` of ``occupancy``) is built here when not given. The counts
    are exact integers, whichever table answers.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
        The volume.
    origin : (3,) float
        World centre of voxel [0, 0, 0].
    voxel_size : float
        Voxel size, world units.
    points : (N, 3) float
        Cube centres, world units.
    half : float
        The cubes' half-side, world units (rounded to whole voxels, at least one).
    table : (nz + 1, ny + 1, nx + 1) int or None
        The volume's summed-area table, to share between calls.

    Returns
    -------
    (N,) float
        Occupied share of each cube, in [0, 1] (the grid's outside counts as empty).
    """
    occ = np.asarray(occupancy, dtype=bool)
    ijk = np.rint((np.asarray(points) - origin) / voxel_size).astype(np.int64)[:, ::-1]  # z y x
    h = max(int(round(half / voxel_size)), 1)
    if len(ijk) == 0:
        return np.zeros(0)
    sat = summed_area_table(occ) if table is None else table
    shape = np.array(occ.shape)
    # Clipping to the grid gives the same boxes as clipping to the cubes' bounding box
    # (which the grid's clip already contains).
    lo = np.clip(ijk - h, 0, shape)
    hi = np.clip(ijk + h + 1, 0, shape)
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


@njit(cache=True)
def _occupied_xyz(occ):
    """(x, y, z) indices ``(N, 3)`` float64 of the occupied voxels of a bool volume in C
    order of the grid: ``np.column_stack(np.nonzero(occ)[::-1]).astype(float)`` in one
    pass, without the index arrays."""
    nz, ny, nx = occ.shape
    count = 0
    for z in range(nz):
        for y in range(ny):
            for x in range(nx):
                if occ[z, y, x]:
                    count += 1
    out = np.empty((count, 3), np.float64)
    k = 0
    for z in range(nz):
        for y in range(ny):
            for x in range(nx):
                if occ[z, y, x]:
                    out[k, 0] = x
                    out[k, 1] = y
                    out[k, 2] = z
                    k += 1
    return out


def occupied_xyz(occupancy: np.ndarray) -> np.ndarray:
    """Grid indices ``(N, 3)`` (x, y, z, float) of the occupied voxels.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
        The volume.

    Returns
    -------
    (N, 3) float
        Voxel indices (whole numbers, in voxels) in C order of the grid, as
        ``np.column_stack(np.nonzero(occupancy)[::-1]).astype(float)`` gives them.
    """
    return _occupied_xyz(np.ascontiguousarray(occupancy, dtype=np.bool_))


def boundary_voxels(occupancy: np.ndarray, occupied: np.ndarray | None = None) -> np.ndarray:
    """Grid indices ``(B, 3)`` (x, y, z, float) of the volume's boundary voxels.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
        The volume.
    occupied : (N, 3) float or None
        Its occupied voxels' indices in C order (:func:`occupied_xyz`), when the caller has
        them: the boundary is then picked from them rather than from the whole grid.

    Returns
    -------
    (B, 3) float
        The occupied voxels with an empty 6-neighbour (the grid's own faces count as
        empty), in C order of the grid (``np.nonzero``'s).
    """
    occ = np.ascontiguousarray(occupancy, dtype=np.bool_)
    xyz = _occupied_xyz(occ) if occupied is None else np.ascontiguousarray(occupied, np.float64)
    iz, iy, ix = np.nonzero(_boundary_mask(occ, xyz)[0])
    return np.column_stack([ix, iy, iz]).astype(np.float64)


@njit(cache=True)
def _boundary_mask(occ, xyz):
    """The boundary voxels of ``occ`` as a mask (same shape), from its occupied voxels'
    indices ``xyz`` (N, 3) (x, y, z), and how many there are (:func:`boundary_voxels`)."""
    nz, ny, nx = occ.shape
    mask = np.zeros(occ.shape, np.bool_)
    count = 0
    for i in range(xyz.shape[0]):
        x = int(xyz[i, 0])
        y = int(xyz[i, 1])
        z = int(xyz[i, 2])
        if (
            z == 0
            or z == nz - 1
            or y == 0
            or y == ny - 1
            or x == 0
            or x == nx - 1
            or not occ[z - 1, y, x]
            or not occ[z + 1, y, x]
            or not occ[z, y - 1, x]
            or not occ[z, y + 1, x]
            or not occ[z, y, x - 1]
            or not occ[z, y, x + 1]
        ):
            mask[z, y, x] = True
            count += 1
    return mask, count


@njit(cache=True)
def _nearest_in_mask(mask, q):
    """Distance ``(N,)`` (voxels) from each point ``q`` (N, 3) (x, y, z, voxel units) to
    the nearest set voxel of ``mask`` (at least one is set).

    Cubic shells of growing Chebyshev radius r around the point's nearest voxel are
    searched until the best distance is below r + 1/2 (a voxel outside the shells is at
    least that far, the point being within 1/2 of the shells' centre in every axis; a
    quarter voxel of slack covers rounding). The distance is
    ``sqrt((dx^2 + dy^2) + dz^2)``, summed in the order a k-d tree of the voxels sums
    it, so the minimum is the very number such a tree answers.
    """
    nz, ny, nx = mask.shape
    out = np.empty(q.shape[0])
    for i in range(q.shape[0]):
        qx, qy, qz = q[i, 0], q[i, 1], q[i, 2]
        cx = int(np.floor(qx + 0.5))
        cy = int(np.floor(qy + 0.5))
        cz = int(np.floor(qz + 0.5))
        # the shells have reached every voxel of the grid once r covers the farthest corner
        far = max(abs(cx), abs(cx - nx + 1), abs(cy), abs(cy - ny + 1), abs(cz), abs(cz - nz + 1))
        best = np.inf
        # no voxel of the grid lies nearer (Chebyshev) than the grid's box
        r = max(0, -cx, cx - nx + 1, -cy, cy - ny + 1, -cz, cz - nz + 1)
        while True:
            for z in range(max(cz - r, 0), min(cz + r, nz - 1) + 1):
                on_z = z == cz - r or z == cz + r
                for y in range(max(cy - r, 0), min(cy + r, ny - 1) + 1):
                    if on_z or y == cy - r or y == cy + r:
                        x0, x1, step = cx - r, cx + r, 1
                    else:  # inside the shell's faces in z and y: only its two x faces
                        x0, x1, step = cx - r, cx + r, max(2 * r, 1)
                    for x in range(x0, x1 + 1, step):
                        if x < 0 or x >= nx or not mask[z, y, x]:
                            continue
                        dx = qx - x
                        dy = qy - y
                        dz = qz - z
                        d = math.sqrt((dx * dx + dy * dy) + dz * dz)
                        if d < best:
                            best = d
            if best < r + 0.25 or r >= far:
                break
            r += 1
        out[i] = best
    return out


def surface_distance(
    occupancy: np.ndarray,
    origin: np.ndarray,
    voxel_size: float,
    points: np.ndarray,
    occupied: np.ndarray | None = None,
) -> np.ndarray:
    """Distance ``(N,)`` (world) from each point to the nearest boundary voxel of the volume.

    On curve-skeleton points this is the local thickness (the inscribed radius): about
    0.06 H in the trunk, 0.03 H in the head, 0.01-0.02 H in hands and feet. Boundary voxels
    are the occupied ones with an empty 6-neighbour (the grid's own faces count as empty,
    :func:`boundary_voxels`); each point searches the grid around itself outwards until
    the nearest is certain, far cheaper than a distance transform of the whole grid (or a
    k-d tree of all the boundary voxels, which answers the same numbers).

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
        The volume.
    origin : (3,) float
        World centre of voxel [0, 0, 0].
    voxel_size : float
        Voxel size, world units.
    points : (N, 3) float
        Query points, world units.
    occupied : (N, 3) float or None
        The volume's occupied voxel indices (:func:`occupied_xyz`), when already found.

    Returns
    -------
    (N,) float
        Distance to the nearest boundary voxel centre, world units (zeros for an empty
        volume).

    Raises
    ------
    ValueError
        When a point is not finite (as the k-d tree did).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0)
    occ = np.ascontiguousarray(occupancy, dtype=np.bool_)
    xyz = _occupied_xyz(occ) if occupied is None else np.ascontiguousarray(occupied, np.float64)
    mask, count = _boundary_mask(occ, xyz)
    if count == 0:
        return np.zeros(len(pts))
    q = np.ascontiguousarray((pts - np.asarray(origin, dtype=np.float64)) / voxel_size)
    if not np.all(np.isfinite(q)):
        raise ValueError("surface_distance: the points must be finite")
    return _nearest_in_mask(mask, q) * float(voxel_size)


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
