"""Numba kernels of the repulsive force field (private; see :mod:`hullskel.worker.curve.field`).

Only the direct sum runs in parallel: the per-voxel passes (normalise, divergence) take
under a millisecond on one thread, less than waking a thread pool on a busy machine.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: Below this many (point, charge) pairs the direct sum runs on one thread: waking the
#: pool costs more than it saves, and far more when the cores are shared and busy.
SERIAL_MAX_PAIRS = 4_000_000


def _direct_kernel(points, cx, cy, cz, force_order, out, i):
    """Raw field at point ``i`` from every charge (coordinates ``cx, cy, cz``) -> ``out[i]``."""
    px = points[i, 0]
    py = points[i, 1]
    pz = points[i, 2]
    sx = 0.0
    sy = 0.0
    sz = 0.0
    if force_order == 3:
        # the paper's n: |d|^4 = r2 * r2, a branch-free loop the compiler vectorises
        for j in range(cx.shape[0]):
            dx = px - cx[j]
            dy = py - cy[j]
            dz = pz - cz[j]
            r2 = dx * dx + dy * dy + dz * dz
            w = 1.0 / (r2 * r2) if r2 > 0.0 else 0.0
            sx += dx * w
            sy += dy * w
            sz += dz * w
    else:
        half = -0.5 * (force_order + 1)
        for j in range(cx.shape[0]):
            dx = px - cx[j]
            dy = py - cy[j]
            dz = pz - cz[j]
            r2 = dx * dx + dy * dy + dz * dz
            w = r2**half if r2 > 0.0 else 0.0
            sx += dx * w
            sy += dy * w
            sz += dz * w
    out[i, 0] = sx
    out[i, 1] = sy
    out[i, 2] = sz


# error_model="numpy" on these and their callers: the default ("python") error model
# checks every division for a zero divisor, and that check alone kept the loops scalar
# (1.7 ns a pair against 0.3-0.6 vectorised; the division by 0 it guards against is
# never taken, the r2 > 0 select drops it)
_point_sum = njit(cache=True, fastmath=True, error_model="numpy", inline="always")(_direct_kernel)


@njit(cache=True, parallel=True, fastmath=True, error_model="numpy")
def _direct_parallel(points, cx, cy, cz, force_order):
    out = np.zeros((points.shape[0], 3))
    for i in prange(points.shape[0]):
        _point_sum(points, cx, cy, cz, force_order, out, i)
    return out


@njit(cache=True, fastmath=True, error_model="numpy")
def _direct_serial(points, cx, cy, cz, force_order):
    out = np.zeros((points.shape[0], 3))
    for i in range(points.shape[0]):
        _point_sum(points, cx, cy, cz, force_order, out, i)
    return out


def direct_field_sum(points: np.ndarray, charges: np.ndarray, force_order: int) -> np.ndarray:
    """Raw field ``sum_i (P - C_i) / |P - C_i|^(n+1)`` at every point (eq. 2), direct sum.

    Parameters
    ----------
    points : (M, 3) float64
        Field points, voxel units, ``(x, y, z)``.
    charges : (C, 3) float64
        Unit charges, voxel units, ``(x, y, z)``; a charge on a point is skipped.
    force_order : int
        ``n``; the magnitude of one charge's force is ``1 / R^n``.

    Returns
    -------
    (M, 3) float64 raw (not normalised) field, ``(fx, fy, fz)``; float64 accumulation.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    # one contiguous array per coordinate: the inner loop streams them (SIMD)
    cx, cy, cz = (np.ascontiguousarray(charges[:, c], dtype=np.float64) for c in range(3))
    run = _direct_serial if len(points) * len(cx) <= SERIAL_MAX_PAIRS else _direct_parallel
    return run(points, cx, cy, cz, int(force_order))


def _prefix_kernel32(px, py, pz, cx, cy, cz, n_charges, force_order):
    """Raw field at ``(px, py, pz)`` from charges ``0 .. n_charges - 1``, float32 (SIMD)."""
    sx = np.float32(0.0)
    sy = np.float32(0.0)
    sz = np.float32(0.0)
    if force_order == 3:
        for j in range(n_charges):
            dx = px - cx[j]
            dy = py - cy[j]
            dz = pz - cz[j]
            r2 = dx * dx + dy * dy + dz * dz
            w = np.float32(1.0) / (r2 * r2) if r2 > 0.0 else np.float32(0.0)
            sx += dx * w
            sy += dy * w
            sz += dz * w
    else:
        half = np.float32(-0.5 * (force_order + 1))
        for j in range(n_charges):
            dx = px - cx[j]
            dy = py - cy[j]
            dz = pz - cz[j]
            r2 = dx * dx + dy * dy + dz * dz
            w = r2**half if r2 > 0.0 else np.float32(0.0)
            sx += dx * w
            sy += dy * w
            sz += dz * w
    return sx, sy, sz


_prefix_sum32 = njit(cache=True, fastmath=True, error_model="numpy", inline="always")(
    _prefix_kernel32
)


@njit(cache=True, parallel=True, fastmath=True, error_model="numpy")
def _prefix_parallel32(points, cx, cy, cz, counts, chunks, force_order):
    out = np.zeros((points.shape[0], 3))
    for k in prange(chunks.shape[0] - 1):
        for i in range(chunks[k], chunks[k + 1]):
            sx, sy, sz = _prefix_sum32(
                points[i, 0], points[i, 1], points[i, 2], cx, cy, cz, counts[i], force_order
            )
            out[i, 0] = sx
            out[i, 1] = sy
            out[i, 2] = sz
    return out


@njit(cache=True, fastmath=True, error_model="numpy")
def _prefix_serial32(points, cx, cy, cz, counts, force_order):
    out = np.zeros((points.shape[0], 3))
    for i in range(points.shape[0]):
        sx, sy, sz = _prefix_sum32(
            points[i, 0], points[i, 1], points[i, 2], cx, cy, cz, counts[i], force_order
        )
        out[i, 0] = sx
        out[i, 1] = sy
        out[i, 2] = sz
    return out


def prefix_field_sum32(
    points: np.ndarray, charges: np.ndarray, counts: np.ndarray, force_order: int
) -> np.ndarray:
    """Raw field at point ``i`` from charges ``0 .. counts[i] - 1``: float32 direct sum.

    The remainder of the split FFT form (:func:`hullskel.worker.curve.field.split_raw_field`): the
    charges a point must add are a prefix of one ordered list.  Terms and sums are
    float32, 8 SIMD lanes against the float64 form's 4 (2-3x faster); offsets are
    integers, exact in float32, and against the float64 sum the direction error is
    about 0.0003 degree on 128-voxel human hulls, below the float32 FFT's.

    Parameters
    ----------
    points : (M, 3) float
        Field points, voxel units, ``(x, y, z)``.
    charges : (C, 3) float
        Unit charges, voxel units, ``(x, y, z)``.
    counts : (M,) int
        How many leading charges each point sums (``0 <= counts[i] <= C``).
    force_order : int

    Returns
    -------
    (M, 3) float64 raw field (float32 accumulation).
    """
    pts = np.ascontiguousarray(points, dtype=np.float32)
    cx, cy, cz = (np.ascontiguousarray(charges[:, c], dtype=np.float32) for c in range(3))
    counts = np.ascontiguousarray(counts, dtype=np.int64)
    pairs = int(counts.sum())
    if pairs <= SERIAL_MAX_PAIRS:
        return _prefix_serial32(pts, cx, cy, cz, counts, int(force_order))
    # static prange schedule: cut the points into chunks of equal work (pairs)
    cum = np.cumsum(counts)
    n_chunks = 32
    chunks = np.searchsorted(cum, np.linspace(0, pairs, n_chunks + 1)[1:-1], side="left")
    chunks = np.concatenate(([0], chunks, [len(counts)])).astype(np.int64)
    return _prefix_parallel32(pts, cx, cy, cz, counts, chunks, int(force_order))


@njit(cache=True)
def scatter_unit(
    shape_z: int, shape_y: int, shape_x: int, idx: np.ndarray, raw: np.ndarray
) -> np.ndarray:
    """Unit vectors of ``raw`` (M, 3) placed at voxel ``idx`` (M, 3) ``(iz, iy, ix)``.

    Returns a ``(nz, ny, nx, 3)`` float32 field, zero elsewhere and where ``raw`` is 0.
    """
    out = np.zeros((shape_z, shape_y, shape_x, 3), dtype=np.float32)
    for i in range(idx.shape[0]):
        fx = raw[i, 0]
        fy = raw[i, 1]
        fz = raw[i, 2]
        norm = np.sqrt(fx * fx + fy * fy + fz * fz)
        if norm > 0.0:
            out[idx[i, 0], idx[i, 1], idx[i, 2], 0] = fx / norm
            out[idx[i, 0], idx[i, 1], idx[i, 2], 1] = fy / norm
            out[idx[i, 0], idx[i, 1], idx[i, 2], 2] = fz / norm
    return out


@njit(cache=True)
def normalise_masked(fx: np.ndarray, fy: np.ndarray, fz: np.ndarray, inside: np.ndarray):
    """Stack three raw component grids into unit vectors ``(nz, ny, nx, 3)`` float32.

    Voxels outside ``inside`` (bool, same shape) and zero vectors get 0.
    """
    nz, ny, nx = inside.shape
    out = np.zeros((nz, ny, nx, 3), dtype=np.float32)
    for z in range(nz):
        for y in range(ny):
            for x in range(nx):
                if not inside[z, y, x]:
                    continue
                a = np.float64(fx[z, y, x])
                b = np.float64(fy[z, y, x])
                c = np.float64(fz[z, y, x])
                norm = np.sqrt(a * a + b * b + c * c)
                if norm > 0.0:
                    out[z, y, x, 0] = a / norm
                    out[z, y, x, 1] = b / norm
                    out[z, y, x, 2] = c / norm
    return out


@njit(cache=True)
def _central_divergence(vectors, inside, z, y, x):
    """Central-difference divergence at interior voxel ``(z, y, x)`` (all six neighbours
    inside), else 0: the one formula both divergence kernels use."""
    if not (
        inside[z, y, x]
        and inside[z, y, x - 1]
        and inside[z, y, x + 1]
        and inside[z, y - 1, x]
        and inside[z, y + 1, x]
        and inside[z - 1, y, x]
        and inside[z + 1, y, x]
    ):
        return 0.0
    d = (
        vectors[z, y, x + 1, 0]
        - vectors[z, y, x - 1, 0]
        + vectors[z, y + 1, x, 1]
        - vectors[z, y - 1, x, 1]
        + vectors[z + 1, y, x, 2]
        - vectors[z - 1, y, x, 2]
    )
    return 0.5 * d


@njit(cache=True)
def unit_divergence(vectors: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Divergence of the unit field by central differences, per voxel (eq. 3).

    Defined where all six 6-neighbours are inside; 0 elsewhere (such voxels touch the
    charge layer and are never seeds).

    Parameters
    ----------
    vectors : (nz, ny, nx, 3) float32 unit field ``(fx, fy, fz)``.
    inside : (nz, ny, nx) bool.

    Returns
    -------
    (nz, ny, nx) float32, per voxel.
    """
    nz, ny, nx = inside.shape
    out = np.zeros((nz, ny, nx), dtype=np.float32)
    for z in range(1, nz - 1):
        for y in range(1, ny - 1):
            for x in range(1, nx - 1):
                out[z, y, x] = _central_divergence(vectors, inside, z, y, x)
    return out


@njit(cache=True)
def unit_divergence_at(vectors, inside, pts, lo):
    """:func:`unit_divergence` visiting only the object voxels ``pts`` (padded box indices
    ``1 .. n``, as :func:`box_coordinates` gives them) of a box whose voxel 0 is ``lo``
    ``(z, y, x)`` in the grid: the same values, without scanning the empty grid (an object
    is a few per cent of its grid)."""
    nz, ny, nx = inside.shape
    out = np.zeros((nz, ny, nx), dtype=np.float32)
    for i in range(pts.shape[0]):
        z = pts[i, 0] - 1 + lo[0]
        y = pts[i, 1] - 1 + lo[1]
        x = pts[i, 2] - 1 + lo[2]
        if z < 1 or z >= nz - 1 or y < 1 or y >= ny - 1 or x < 1 or x >= nx - 1:
            continue
        out[z, y, x] = _central_divergence(vectors, inside, z, y, x)
    return out


@njit(cache=True)
def occupied_bounds(occ):
    """Half-open bounds ``(z0, z1, y0, y1, x0, x1)`` of the True voxels of ``occ`` in one
    pass (three ``any`` reductions read the grid three times); ``z0 = -1`` when empty."""
    nz, ny, nx = occ.shape
    b = np.array([-1, -1, ny, -1, nx, -1], dtype=np.int64)
    for z in range(nz):
        for y in range(ny):
            for x in range(nx):
                if occ[z, y, x]:
                    if b[0] < 0:
                        b[0] = z
                    b[1] = z + 1
                    b[2] = min(b[2], y)
                    b[3] = max(b[3], y + 1)
                    b[4] = min(b[4], x)
                    break
            for x in range(nx - 1, -1, -1):
                if occ[z, y, x]:
                    b[5] = max(b[5], x + 1)
                    break
    return b


def spectral_product(qhat, octant, comp, out):
    """``out = qhat * K_comp`` with ``K_comp = -i * A`` folded from its octant.

    ``octant`` ``(hz + 1, hy + 1, Lx // 2 + 1)`` holds the real factor ``A`` of the kernel
    spectrum of component ``comp`` (0 x, 1 y, 2 z) for ``0 <= j <= L / 2`` per axis; the
    symmetric kernel table makes ``A`` even in every frequency axis but its own, where it
    is odd (``A(L - j) = -A(j)``).  ``qhat`` and ``out``: ``(Ly, Lz, Lx // 2 + 1)`` complex
    (y-major: the layout of :func:`hullskel.worker.curve.field._forward`), C-contiguous.

    The kernel works on the arrays' (re, im) float pairs: ``-i A q = A q.imag - i A q.real``
    is two real products, which vectorise; numba's complex arithmetic did not (the same
    float32 products, so the same bits).
    """
    real = np.float32 if qhat.dtype == np.complex64 else np.float64
    _spectral_product_pairs(qhat.view(real), octant.astype(real, copy=False), comp, out.view(real))


@njit(cache=True, parallel=True)
def _spectral_product_pairs(q, octant, comp, o):
    """:func:`spectral_product` on ``(Ly, Lz, 2 W)`` float views of the complex arrays."""
    for jy in prange(q.shape[0]):
        _product_plane(q, octant, comp, o, np.int64(jy))  # prange counts unsigned


@njit(cache=True)
def _product_plane(q, octant, comp, o, jy):
    """One ``jy`` plane of :func:`spectral_product` (a function: prange bodies keep no
    conditionally assigned scalars)."""
    ny, nz = q.shape[0], q.shape[1]
    nx = q.shape[2] // 2
    hz = octant.shape[0] - 1
    hy = octant.shape[1] - 1
    fy = jy if jy <= hy else ny - jy
    one = o.dtype.type(1.0)
    sy = -one if (jy > hy and comp == 1) else one
    for jz in range(nz):
        fz = jz if jz <= hz else nz - jz
        s = -sy if (jz > hz and comp == 2) else sy
        a = octant[fz, fy]
        qr = q[jy, jz]
        orow = o[jy, jz]
        for jx in range(nx):
            v = a[jx] * s
            orow[2 * jx] = v * qr[2 * jx + 1]
            orow[2 * jx + 1] = -(v * qr[2 * jx])


@njit(cache=True, inline="always")
def _alias_offsets(pz, py, px, cz, cy, cx, j, skip, half, length):
    """Offset ``d`` of a point from sorted charge ``j``, the table's offset ``w`` (one
    period back beyond ``L / 2``) and ``keep`` (0 where an earlier axis counted the pair)."""
    dz = pz - cz[j]
    dy = py - cy[j]
    dx = px - cx[j]
    keep = np.float32((abs(dz) < skip[0]) & (abs(dy) < skip[1]))
    wz = dz - length[0] * (np.float32(dz > half[0]) - np.float32(dz < -half[0]))
    wy = dy - length[1] * (np.float32(dy > half[1]) - np.float32(dy < -half[1]))
    wx = dx - length[2] * (np.float32(dx > half[2]) - np.float32(dx < -half[2]))
    return dz, dy, dx, wz, wy, wx, keep


@njit(cache=True, fastmath=True, error_model="numpy")
def _alias_run(pz, py, px, cz, cy, cx, j0, j1, skip, half, length, force_order):
    """Correction at point ``(pz, py, px)`` (float32) from the sorted charges
    ``j0 .. j1 - 1``: per pair ``k(d) - T(d mod L)``, where ``T`` is the periodic table the
    FFT used (offset ``w = d`` while ``|d| < L / 2``, the other period's ``d -+ L`` beyond,
    and at ``|d| = L / 2`` the offset ``L / 2`` with the component odd along that axis
    zeroed: the symmetric table).  Pairs with ``|d_z| >= skip[0]`` or ``|d_y| >= skip[1]``
    are left out (an earlier axis counted them).  float32 and branch-free, so the loop of
    ``n = 3`` vectorises: offsets are small integers, exact in float32.  The loop runs
    over slices of the charge columns: indexed from ``j0`` directly, LLVM did not see the
    unit stride and gathered every load (half the speed, the same sums).
    Returns ``(fz, fy, fx)``."""
    zero = np.float32(0.0)
    hz, hy, hx = half[0], half[1], half[2]
    sz = zero
    sy = zero
    sx = zero
    cz = cz[j0:j1]
    cy = cy[j0:j1]
    cx = cx[j0:j1]
    if force_order == 3:
        for j in range(cz.shape[0]):
            dz, dy, dx, wz, wy, wx, keep = _alias_offsets(
                pz, py, px, cz, cy, cx, j, skip, half, length
            )
            r2 = dz * dz + dy * dy + dx * dx
            s2 = wz * wz + wy * wy + wx * wx
            s2 += np.float32(s2 == zero)  # w = 0 there: any finite weight
            w = keep / (r2 * r2)
            t = keep / (s2 * s2)
            sz += dz * w - np.float32(abs(dz) != hz) * wz * t
            sy += dy * w - np.float32(abs(dy) != hy) * wy * t
            sx += dx * w - np.float32(abs(dx) != hx) * wx * t
    else:
        e = np.float32(-0.5 * (force_order + 1))
        for j in range(cz.shape[0]):
            dz, dy, dx, wz, wy, wx, keep = _alias_offsets(
                pz, py, px, cz, cy, cx, j, skip, half, length
            )
            r2 = dz * dz + dy * dy + dx * dx
            s2 = wz * wz + wy * wy + wx * wx
            s2 += np.float32(s2 == zero)
            w = keep * r2**e
            t = keep * s2**e
            sz += dz * w - np.float32(abs(dz) != hz) * wz * t
            sy += dy * w - np.float32(abs(dy) != hy) * wy * t
            sx += dx * w - np.float32(abs(dx) != hx) * wx * t
    return sz, sy, sx


def alias_correction(points, charges, half, length, force_order):
    """Exact correction of a circular FFT convolution at ``points``: for every pair with
    ``|d_a| >= L_a / 2`` on some axis (``d = point - charge``, ``(z, y, x)`` integers), the
    true kernel minus the table entry the FFT added (:func:`_alias_run`).

    Per axis the charges are sorted by that coordinate, so the pairs of a point lie in
    two runs of the sorted list; a pair beyond half a period on several axes is counted
    on the first.  Returns ``(M, 3)`` float64 ``(fz, fy, fx)`` (float32 sums).
    """
    return _alias_correction(
        np.ascontiguousarray(points, dtype=np.int64),
        np.ascontiguousarray(charges, dtype=np.int64),
        np.asarray(half, dtype=np.int64),
        np.asarray(length, dtype=np.int64),
        int(force_order),
    )


def add_alias_correction(fx, fy, fz, points, charges, half, length, force_order):
    """:func:`alias_correction` added in place to the raw component grids ``fx, fy, fz``
    (float32 or float64 box grids; ``points`` are padded indices ``1 .. n`` of them).

    The same float32 sums, added to each grid voxel once as :func:`alias_correction`
    returns them, without gathering the touched rows in numpy (that cost a third of the
    correction on human boxes).
    """
    pts = np.ascontiguousarray(points, dtype=np.int64)
    corr = alias_correction(pts, charges, half, length, force_order)
    _add_rows(fx, fy, fz, pts, corr)


@njit(cache=True)
def _add_rows(fx, fy, fz, pts, corr):
    """``f*[p - 1] += corr`` (in the grid's dtype) at the points whose row is not all 0."""
    for i in range(pts.shape[0]):
        cz = corr[i, 0]
        cy = corr[i, 1]
        cx = corr[i, 2]
        if cz == 0.0 and cy == 0.0 and cx == 0.0:
            continue
        z = pts[i, 0] - 1
        y = pts[i, 1] - 1
        x = pts[i, 2] - 1
        fx[z, y, x] += fx.dtype.type(cx)
        fy[z, y, x] += fy.dtype.type(cy)
        fz[z, y, x] += fz.dtype.type(cz)


@njit(cache=True, parallel=True)
def _alias_correction(points, charges, half, length, force_order):
    m = points.shape[0]
    nc = charges.shape[0]
    out = np.zeros((m, 3))
    if m == 0 or nc == 0:
        return out
    big = np.float32(1e30)
    half32 = half.astype(np.float32)
    length32 = length.astype(np.float32)
    cand = np.empty(m, dtype=np.int64)
    cz = np.empty(nc, dtype=np.float32)
    cy = np.empty(nc, dtype=np.float32)
    cx = np.empty(nc, dtype=np.float32)
    for axis in range(3):
        h = half[axis]
        lo = charges[:, axis].min()
        hi = charges[:, axis].max()
        # Only the points with a charge half a period away take part: on a human box a
        # few thousand of ~25k (head and feet, hands), and visiting the others cost
        # more than the pairs themselves.
        k = _alias_candidates(points, axis, h, lo, hi, cand)
        if k == 0:
            continue
        starts = _sort_charges(charges, axis, lo, hi, cz, cy, cx)
        skip = np.empty(2, dtype=np.float32)
        skip[0] = half32[0] if axis >= 1 else big
        skip[1] = half32[1] if axis >= 2 else big
        for t in prange(k):
            _alias_point(
                points, cand[t], axis, h, lo, starts, cz, cy, cx, skip, half32, length32,
                force_order, out,
            )  # fmt: skip
    return out


@njit(cache=True)
def _alias_candidates(points, axis, h, lo, hi, cand):
    """Indices (into ``cand``) of the points with a charge at least ``h`` away on ``axis``
    (charge coordinates span ``lo .. hi``); returns how many."""
    k = 0
    for i in range(points.shape[0]):
        pa = points[i, axis]
        if pa - h >= lo or pa + h <= hi:
            cand[k] = i
            k += 1
    return k


@njit(cache=True)
def _sort_charges(charges, axis, lo, hi, cz, cy, cx):
    """Counting sort of the charges by their ``axis`` coordinate (small integers ``lo ..
    hi``; stable, so the sums' order is that of a stable sort) into the float32 columns
    ``cz, cy, cx``.  Returns ``starts``: ``starts[v - lo]`` is the first sorted charge
    whose coordinate is ``>= v`` (``v = lo .. hi + 1``)."""
    nc = charges.shape[0]
    nv = hi - lo + 1
    starts = np.zeros(nv + 1, dtype=np.int64)
    for j in range(nc):
        starts[charges[j, axis] - lo + 1] += 1
    for v in range(nv):
        starts[v + 1] += starts[v]
    fill = starts[:nv].copy()
    for j in range(nc):
        v = charges[j, axis] - lo
        s = fill[v]
        fill[v] = s + 1
        cz[s] = charges[j, 0]
        cy[s] = charges[j, 1]
        cx[s] = charges[j, 2]
    return starts


@njit(cache=True)
def _alias_point(
    points, i, axis, h, lo, starts, cz, cy, cx, skip, half32, length32, force_order, out
):
    """The pairs of point ``i`` beyond half a period (``h``) on ``axis``: charges at
    coordinate ``<= p - h`` and ``>= p + h``, two runs of the sorted list."""
    nc = cz.shape[0]
    nv = starts.shape[0] - 1
    pa = points[i, axis]
    e = pa - h + 1 - lo
    end = 0 if e <= 0 else (nc if e >= nv else starts[e])
    b = pa + h - lo
    begin = nc if b >= nv else (0 if b <= 0 else starts[b])
    pz = np.float32(points[i, 0])
    py = np.float32(points[i, 1])
    px = np.float32(points[i, 2])
    if end > 0:
        fz, fy, fx = _alias_run(pz, py, px, cz, cy, cx, 0, end, skip, half32, length32, force_order)
        out[i, 0] += fz
        out[i, 1] += fy
        out[i, 2] += fx
    if begin < nc:
        fz, fy, fx = _alias_run(
            pz, py, px, cz, cy, cx, begin, nc, skip, half32, length32, force_order
        )
        out[i, 0] += fz
        out[i, 1] += fy
        out[i, 2] += fx


@njit(cache=True)
def box_coordinates(occ):
    """The charge layer of a box and the coordinates of its object voxels and charges.

    Returns ``(q, pts, chs)``: ``q`` (``n + 2`` per axis) bool, as
    :func:`hullskel.worker.curve.field.charge_layer`; ``pts`` ``(M, 3)`` and ``chs``
    ``(C, 3)`` int64 ``(z, y, x)`` indices in ``q``'s padded grid, C order (as
    ``np.argwhere``).
    """
    nz, ny, nx = occ.shape
    q = np.zeros((nz + 2, ny + 2, nx + 2), dtype=np.bool_)
    m = 0
    for z in range(nz):
        for y in range(ny):
            for x in range(nx):
                if occ[z, y, x]:
                    m += 1
                    q[z, y + 1, x + 1] = True
                    q[z + 2, y + 1, x + 1] = True
                    q[z + 1, y, x + 1] = True
                    q[z + 1, y + 2, x + 1] = True
                    q[z + 1, y + 1, x] = True
                    q[z + 1, y + 1, x + 2] = True
    pts = np.empty((m, 3), dtype=np.int64)
    k = 0
    for z in range(nz):
        for y in range(ny):
            for x in range(nx):
                if occ[z, y, x]:
                    q[z + 1, y + 1, x + 1] = False
                    pts[k, 0] = z + 1
                    pts[k, 1] = y + 1
                    pts[k, 2] = x + 1
                    k += 1
    c = 0
    for z in range(nz + 2):
        for y in range(ny + 2):
            for x in range(nx + 2):
                if q[z, y, x]:
                    c += 1
    chs = np.empty((c, 3), dtype=np.int64)
    k = 0
    for z in range(nz + 2):
        for y in range(ny + 2):
            for x in range(nx + 2):
                if q[z, y, x]:
                    chs[k, 0] = z
                    chs[k, 1] = y
                    chs[k, 2] = x
                    k += 1
    return q, pts, chs


@njit(cache=True)
def normalise_at(fx, fy, fz, pts, lo, shape_z, shape_y, shape_x):
    """Unit vectors of the raw components (box grids) at the object voxels ``pts``
    (padded box indices ``1 .. n``), placed in a ``(nz, ny, nx, 3)`` float32 grid of the
    whole volume whose box starts at ``lo`` ``(z, y, x)``; 0 elsewhere and where the
    field is 0."""
    out = np.zeros((shape_z, shape_y, shape_x, 3), dtype=np.float32)
    for i in range(pts.shape[0]):
        z = pts[i, 0] - 1
        y = pts[i, 1] - 1
        x = pts[i, 2] - 1
        a = np.float64(fx[z, y, x])
        b = np.float64(fy[z, y, x])
        c = np.float64(fz[z, y, x])
        norm = np.sqrt(a * a + b * b + c * c)
        if norm > 0.0:
            out[z + lo[0], y + lo[1], x + lo[2], 0] = a / norm
            out[z + lo[0], y + lo[1], x + lo[2], 1] = b / norm
            out[z + lo[0], y + lo[1], x + lo[2], 2] = c / norm
    return out
