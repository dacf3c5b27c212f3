"""Numba kernels of the repulsive force field (private; see :mod:`worker.field`).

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


_point_sum = njit(cache=True, fastmath=True, inline="always")(_direct_kernel)


@njit(cache=True, parallel=True, fastmath=True)
def _direct_parallel(points, cx, cy, cz, force_order):
    out = np.zeros((points.shape[0], 3))
    for i in prange(points.shape[0]):
        _point_sum(points, cx, cy, cz, force_order, out, i)
    return out


@njit(cache=True, fastmath=True)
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
                if not (
                    inside[z, y, x]
                    and inside[z, y, x - 1]
                    and inside[z, y, x + 1]
                    and inside[z, y - 1, x]
                    and inside[z, y + 1, x]
                    and inside[z - 1, y, x]
                    and inside[z + 1, y, x]
                ):
                    continue
                d = (
                    vectors[z, y, x + 1, 0]
                    - vectors[z, y, x - 1, 0]
                    + vectors[z, y + 1, x, 1]
                    - vectors[z, y - 1, x, 1]
                    + vectors[z + 1, y, x, 2]
                    - vectors[z - 1, y, x, 2]
                )
                out[z, y, x] = 0.5 * d
    return out
