"""Numba streamline tracer of the curve skeleton (private; see :mod:`hullskel.worker.curve.streamlines`).

Points are voxel-space ``(x, y, z)``; grids are ``[z, y, x]``.
"""

from __future__ import annotations

import numpy as np
from hullskel.worker.curve.trilinear import trilinear
from numba import njit

#: How a trace ended (``end_kind``).
END_CRITICAL = 0  # reached a critical point (``end_ref`` = its index)
END_SKELETON = 1  # entered a voxel of another polyline (``end_ref`` = polyline id)
END_STALL = 2  # stopped moving: a sink the cell test missed (pinched or flat field)
END_EXIT = 3  # left the object or the grid
END_STEPS = 4  # ran out of steps


@njit(cache=True, inline="always")
def _unit_at(vectors, x, y, z):
    """Normalised trilinear field; zero vector where it vanishes."""
    fx, fy, fz = trilinear(vectors, x, y, z)
    n = np.sqrt(fx * fx + fy * fy + fz * fz)
    if n < 1e-12:
        return 0.0, 0.0, 0.0
    return fx / n, fy / n, fz / n


@njit(cache=True)
def _rk4(vectors, x, y, z, h):
    """One RK4 step of length ``h`` voxels on the normalised field; (dx, dy, dz)."""
    k1x, k1y, k1z = _unit_at(vectors, x, y, z)
    k2x, k2y, k2z = _unit_at(vectors, x + 0.5 * h * k1x, y + 0.5 * h * k1y, z + 0.5 * h * k1z)
    k3x, k3y, k3z = _unit_at(vectors, x + 0.5 * h * k2x, y + 0.5 * h * k2y, z + 0.5 * h * k2z)
    k4x, k4y, k4z = _unit_at(vectors, x + h * k3x, y + h * k3y, z + h * k3z)
    dx = h * (k1x + 2 * k2x + 2 * k3x + k4x) / 6.0
    dy = h * (k1y + 2 * k2y + 2 * k3y + k4y) / 6.0
    dz = h * (k1z + 2 * k2z + 2 * k3z + k4z) / 6.0
    return dx, dy, dz


@njit(cache=True, inline="always")
def _voxel(x, y, z, nz, ny, nx):
    """Nearest voxel ``(iz, iy, ix)``; ``(-1, -1, -1)`` off the grid."""
    ix = int(np.floor(x + 0.5))
    iy = int(np.floor(y + 0.5))
    iz = int(np.floor(z + 0.5))
    if ix < 0 or iy < 0 or iz < 0 or ix >= nx or iy >= ny or iz >= nz:
        return -1, -1, -1
    return iz, iy, ix


@njit(cache=True)
def _near_critical(crit_grid, crit_pos, x, y, z, radius, skip):
    """Index of a critical point within ``radius`` voxels (not ``skip``), else -1."""
    nz, ny, nx = crit_grid.shape
    iz, iy, ix = _voxel(x, y, z, nz, ny, nx)
    if iz < 0:
        return -1
    best = -1
    bd = radius * radius
    for a in range(max(iz - 1, 0), min(iz + 2, nz)):
        for b in range(max(iy - 1, 0), min(iy + 2, ny)):
            for c in range(max(ix - 1, 0), min(ix + 2, nx)):
                k = crit_grid[a, b, c]
                if k < 0 or k == skip:
                    continue
                d = (crit_pos[k, 0] - x) ** 2 + (crit_pos[k, 1] - y) ** 2
                d += (crit_pos[k, 2] - z) ** 2
                if d < bd:
                    bd = d
                    best = k
    return best


@njit(cache=True)
def trace(
    vectors,
    inside,
    owner,
    owner_index,
    crit_grid,
    crit_pos,
    x0,
    y0,
    z0,
    start_crit,
    own_id,
    step_min,
    step_max,
    crit_radius,
    free_radius,
    max_steps,
):
    """Follow the normalised field from ``(x0, y0, z0)`` until a stop condition.

    Adaptive step as pfSkel: between ``step_min`` and ``step_max`` voxels, doubled after a
    turn under 10 degrees and halved (and the step retried) over 70 degrees.

    Parameters
    ----------
    vectors : (nz, ny, nx, 3) float32 unit field.
    inside : (nz, ny, nx) bool.
    owner, owner_index : (nz, ny, nx) int32
        Polyline id (-1 none) and point index of the skeleton voxel there.
    crit_grid : (nz, ny, nx) int32
        Critical point index at the voxel nearest each critical point, -1 elsewhere.
    crit_pos : (K, 3) float64 critical positions.
    start_crit : int
        Critical point the trace leaves from (ignored as a stop), or -1.
    own_id : int
        This polyline's id (its own voxels never stop it).
    crit_radius : float
        Stop within this distance (voxels) of a critical point.
    free_radius : float
        Skeleton hits are ignored within this distance of the start (a saddle's second
        exit starts on its first).
    max_steps : int

    Returns
    -------
    points : (M, 3) float64, starting with ``(x0, y0, z0)``.
    end_kind : int (``END_*``), end_ref : int, end_index : int
        ``end_ref`` is the critical point or polyline reached; ``end_index`` the point
        index on that polyline.
    """
    nz, ny, nx = inside.shape
    pts = np.empty((max_steps + 2, 3))
    pts[0, 0], pts[0, 1], pts[0, 2] = x0, y0, z0
    n = 1
    x, y, z = x0, y0, z0
    h = step_min
    px, py, pz = 0.0, 0.0, 0.0  # previous step direction
    have_prev = False
    anchor_x, anchor_y, anchor_z = x0, y0, z0
    anchor_step = 0
    end_kind, end_ref, end_index = END_STEPS, -1, -1
    for step in range(max_steps):
        cos_turn = 1.0
        dx, dy, dz = _rk4(vectors, x, y, z, h)
        dn = np.sqrt(dx * dx + dy * dy + dz * dz)
        if dn < 1e-9 * h:
            end_kind = END_STALL
            break
        if have_prev:
            cos_turn = (dx * px + dy * py + dz * pz) / dn
            if cos_turn < 0.3420201433256687 and h > step_min:  # > 70 degrees: retry
                h = max(0.5 * h, step_min)
                continue
        x += dx
        y += dy
        z += dz
        if have_prev and cos_turn > 0.984807753012208:  # < 10 degrees
            h = min(2.0 * h, step_max)
        px, py, pz = dx / dn, dy / dn, dz / dn
        have_prev = True
        pts[n, 0], pts[n, 1], pts[n, 2] = x, y, z
        n += 1
        iz, iy, ix = _voxel(x, y, z, nz, ny, nx)
        if iz < 0 or not inside[iz, iy, ix]:
            end_kind = END_EXIT
            break
        k = _near_critical(crit_grid, crit_pos, x, y, z, crit_radius, start_crit)
        if k >= 0:
            pts[n, 0], pts[n, 1], pts[n, 2] = crit_pos[k, 0], crit_pos[k, 1], crit_pos[k, 2]
            n += 1
            end_kind, end_ref = END_CRITICAL, k
            break
        o = owner[iz, iy, ix]
        if o >= 0 and o != own_id:
            d2 = (x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2
            if d2 > free_radius * free_radius:
                end_kind, end_ref, end_index = END_SKELETON, o, owner_index[iz, iy, ix]
                break
        # a trace that circles in place has found a sink the cell test missed
        if step - anchor_step >= 40:
            moved = (x - anchor_x) ** 2 + (y - anchor_y) ** 2 + (z - anchor_z) ** 2
            if moved < 1.0:
                end_kind = END_STALL
                break
            anchor_x, anchor_y, anchor_z, anchor_step = x, y, z, step
    return pts[:n].copy(), end_kind, end_ref, end_index


@njit(cache=True)
def mark(owner, owner_index, points, pid):
    """Claim the voxels nearest ``points`` (M, 3) for polyline ``pid`` where unclaimed."""
    nz, ny, nx = owner.shape
    for i in range(points.shape[0]):
        iz, iy, ix = _voxel(points[i, 0], points[i, 1], points[i, 2], nz, ny, nx)
        if iz >= 0 and owner[iz, iy, ix] < 0:
            owner[iz, iy, ix] = pid
            owner_index[iz, iy, ix] = i


@njit(cache=True)
def divergence_minima(divergence: np.ndarray, inside: np.ndarray, below: float) -> np.ndarray:
    """26-neighbourhood local minima (ties count) of the divergence below ``below``.

    Only voxels whose 26 neighbours are all inside count (the divergence is defined
    there).  Returns ``(K, 3)`` int64 ``(iz, iy, ix)``, C order.
    """
    nz, ny, nx = inside.shape
    out = []
    for z in range(1, nz - 1):
        for y in range(1, ny - 1):
            for x in range(1, nx - 1):
                d = divergence[z, y, x]
                if not d < below:
                    continue
                ok = True
                for a in range(-1, 2):
                    for b in range(-1, 2):
                        for c in range(-1, 2):
                            if not inside[z + a, y + b, x + c]:
                                ok = False
                            elif divergence[z + a, y + b, x + c] < d:
                                ok = False
                if ok:
                    out.append((z, y, x))
    res = np.zeros((len(out), 3), dtype=np.int64)
    for i in range(len(out)):
        res[i, 0], res[i, 1], res[i, 2] = out[i]
    return res


@njit(cache=True)
def bridge_path(inside: np.ndarray, label: np.ndarray) -> np.ndarray:
    """Shortest 26-connected inside path from label-0 voxels to any voxel labelled > 0.

    Breadth-first from every voxel labelled 0 at once (C order, fixed neighbour order:
    deterministic).  Returns ``(M, 3)`` int64 ``(iz, iy, ix)`` from a label-0 voxel to
    the first labelled voxel reached; empty when none is reachable.
    """
    nz, ny, nx = inside.shape
    n = nz * ny * nx
    parent = np.full(n, -2, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    head = 0
    tail = 0
    flat = label.ravel()
    for i in range(n):
        if flat[i] == 0:
            parent[i] = -1
            queue[tail] = i
            tail += 1
    hit = -1
    while head < tail and hit < 0:
        cur = queue[head]
        head += 1
        z = cur // (ny * nx)
        y = (cur // nx) % ny
        x = cur % nx
        for a in range(-1, 2):
            for b in range(-1, 2):
                for c in range(-1, 2):
                    zz, yy, xx = z + a, y + b, x + c
                    if zz < 0 or yy < 0 or xx < 0 or zz >= nz or yy >= ny or xx >= nx:
                        continue
                    j = (zz * ny + yy) * nx + xx
                    if parent[j] != -2 or not inside[zz, yy, xx]:
                        continue
                    parent[j] = cur
                    if flat[j] > 0:
                        hit = j
                        break
                    queue[tail] = j
                    tail += 1
                if hit >= 0:
                    break
            if hit >= 0:
                break
    if hit < 0:
        return np.zeros((0, 3), dtype=np.int64)
    m = 0
    j = hit
    while j >= 0:
        m += 1
        j = parent[j]
    out = np.zeros((m, 3), dtype=np.int64)
    j = hit
    for k in range(m - 1, -1, -1):
        out[k, 0] = j // (ny * nx)
        out[k, 1] = (j // nx) % ny
        out[k, 2] = j % nx
        j = parent[j]
    return out


@njit(cache=True)
def decimate_indices(points: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of polyline points kept at least ``spacing`` apart; both ends kept.

    The last interior point is dropped when it sits within half a spacing of the end.
    """
    m = points.shape[0]
    keep = np.empty(m, dtype=np.int64)
    if m <= 2 or spacing <= 0:
        for i in range(m):
            keep[i] = i
        return keep
    keep[0] = 0
    n = 1
    s2 = spacing * spacing
    for i in range(1, m - 1):
        j = keep[n - 1]
        d = 0.0
        for c in range(3):
            d += (points[i, c] - points[j, c]) ** 2
        if d >= s2:
            keep[n] = i
            n += 1
    j = keep[n - 1]
    d = 0.0
    for c in range(3):
        d += (points[m - 1, c] - points[j, c]) ** 2
    if n > 1 and d < 0.25 * s2:
        n -= 1
    keep[n] = m - 1
    return keep[: n + 1].copy()


@njit(cache=True, parallel=False)
def nearest_distance(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` (M, 3) to the nearest of ``others`` (C, 3); both
    finite (NaN-free).  ``inf`` for every point when C = 0.

    The squared distances ``(dx^2 + dy^2) + dz^2`` of one point go to a buffer (a loop
    over separate x, y, z columns, which vectorises), and their least is taken on the
    buffer's bits as int64: a non-negative float orders as its bit pattern, and an
    integer minimum vectorises where a float one did not.  The same minimum, so the same
    distances as one scalar loop (3.5x faster on a 300 x 8000 case).
    """
    n = others.shape[0]
    out = np.full(points.shape[0], np.inf)
    if n == 0:
        return out
    ox = np.empty(n)
    oy = np.empty(n)
    oz = np.empty(n)
    for j in range(n):
        ox[j] = others[j, 0]
        oy[j] = others[j, 1]
        oz[j] = others[j, 2]
    d2 = np.empty(n)
    bits = d2.view(np.int64)
    least = np.empty(1, np.int64)
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        for j in range(n):
            a = px - ox[j]
            b = py - oy[j]
            c = pz - oz[j]
            d2[j] = a * a + b * b + c * c
        best = bits[0]
        for j in range(1, n):
            v = bits[j]
            best = v if v < best else best
        least[0] = best
        out[i] = np.sqrt(least.view(np.float64)[0])
    return out


@njit(cache=True)
def polyline_length(points: np.ndarray) -> float:
    """Length of a polyline (M, 3), voxels."""
    total = 0.0
    for i in range(1, points.shape[0]):
        d = 0.0
        for c in range(3):
            d += (points[i, c] - points[i - 1, c]) ** 2
        total += np.sqrt(d)
    return total
