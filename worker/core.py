"""Numba helpers shared by the curve-skeleton kernels (field, critical points, streamlines).

Voxel-space convention used by every kernel here: a point is ``(x, y, z)`` in voxel
units, with voxel ``[iz, iy, ix]`` centred at ``(ix, iy, iz)``; vector fields are
arrays ``(nz, ny, nx, 3)`` whose last axis holds the ``(fx, fy, fz)`` components.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _floor_cell(v: float, n: int) -> tuple[int, float]:
    """Cell index ``i`` in ``[0, n - 2]`` and local coordinate ``t`` in [0, 1] of ``v``."""
    i = int(np.floor(v))
    if i < 0:
        i = 0
    elif i > n - 2:
        i = n - 2
    return i, v - i


@njit(cache=True)
def trilinear(field: np.ndarray, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Trilinear interpolation of a vector field at a voxel-space point.

    Parameters
    ----------
    field : (nz, ny, nx, 3) float array
        Vector field, components ``(fx, fy, fz)``; every axis must be >= 2 long.
    x, y, z : float
        Point in voxel units; points outside the grid are extrapolated from the
        nearest boundary cell (callers stop before that matters).

    Returns
    -------
    (fx, fy, fz) : tuple of float
    """
    nz, ny, nx = field.shape[0], field.shape[1], field.shape[2]
    ix, tx = _floor_cell(x, nx)
    iy, ty = _floor_cell(y, ny)
    iz, tz = _floor_cell(z, nz)
    out = np.zeros(3)
    for c in range(3):
        c000 = field[iz, iy, ix, c]
        c001 = field[iz, iy, ix + 1, c]
        c010 = field[iz, iy + 1, ix, c]
        c011 = field[iz, iy + 1, ix + 1, c]
        c100 = field[iz + 1, iy, ix, c]
        c101 = field[iz + 1, iy, ix + 1, c]
        c110 = field[iz + 1, iy + 1, ix, c]
        c111 = field[iz + 1, iy + 1, ix + 1, c]
        c00 = c000 + (c001 - c000) * tx
        c01 = c010 + (c011 - c010) * tx
        c10 = c100 + (c101 - c100) * tx
        c11 = c110 + (c111 - c110) * tx
        c0 = c00 + (c01 - c00) * ty
        c1 = c10 + (c11 - c10) * ty
        out[c] = c0 + (c1 - c0) * tz
    return out[0], out[1], out[2]


@njit(cache=True)
def cell_value_and_jacobian(
    corners: np.ndarray, tx: float, ty: float, tz: float
) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear interpolant of one cell and its Jacobian at local coordinates.

    Parameters
    ----------
    corners : (2, 2, 2, 3) float array
        Field at the cell corners, indexed ``[dz, dy, dx, component]``.
    tx, ty, tz : float
        Local coordinates in [0, 1] (values outside extrapolate).

    Returns
    -------
    value : (3,) float64
        Interpolated ``(fx, fy, fz)``.
    jac : (3, 3) float64
        ``jac[i, j] = d f_i / d x_j`` with ``x_j`` in ``(x, y, z)`` order, per voxel.
    """
    value = np.zeros(3)
    jac = np.zeros((3, 3))
    for dz in range(2):
        wz = tz if dz else 1.0 - tz
        gz = 1.0 if dz else -1.0
        for dy in range(2):
            wy = ty if dy else 1.0 - ty
            gy = 1.0 if dy else -1.0
            for dx in range(2):
                wx = tx if dx else 1.0 - tx
                gx = 1.0 if dx else -1.0
                w = wx * wy * wz
                for c in range(3):
                    f = corners[dz, dy, dx, c]
                    value[c] += w * f
                    jac[c, 0] += gx * wy * wz * f
                    jac[c, 1] += wx * gy * wz * f
                    jac[c, 2] += wx * wy * gz * f
    return value, jac
