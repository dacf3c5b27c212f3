"""Slow, obviously-correct reference twins of the curve-skeleton kernels.

- :func:`naive_charges` / :func:`naive_unit_field`: the repulsive field by a numpy
  direct sum over every (object voxel, charge) pair, float64.
- :func:`naive_critical_points`: brute-force zero search of the trilinear interpolant
  on a fine lattice in every cell.
"""

from __future__ import annotations

import itertools

import numpy as np

_SIX = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))


def naive_charges(occupancy: np.ndarray) -> np.ndarray:
    """Voxels outside the object with an object 6-neighbour, as (C, 3) ``(x, y, z)``."""
    occ = np.asarray(occupancy, dtype=bool)
    nz, ny, nx = occ.shape
    out = []
    for z in range(-1, nz + 1):
        for y in range(-1, ny + 1):
            for x in range(-1, nx + 1):
                if 0 <= z < nz and 0 <= y < ny and 0 <= x < nx and occ[z, y, x]:
                    continue
                for dz, dy, dx in _SIX:
                    zz, yy, xx = z + dz, y + dy, x + dx
                    if 0 <= zz < nz and 0 <= yy < ny and 0 <= xx < nx and occ[zz, yy, xx]:
                        out.append((x, y, z))
                        break
    return np.asarray(out, dtype=np.float64).reshape(-1, 3)


def naive_raw_field(occupancy: np.ndarray, force_order: int = 3) -> np.ndarray:
    """Raw field ``sum (P - C) / |P - C|^(n+1)`` at object voxels; (nz, ny, nx, 3), 0 outside."""
    occ = np.asarray(occupancy, dtype=bool)
    charges = naive_charges(occ)
    out = np.zeros(occ.shape + (3,))
    for z, y, x in np.argwhere(occ):
        d = np.array([x, y, z], dtype=np.float64) - charges
        r = np.linalg.norm(d, axis=1)
        out[z, y, x] = (d / r[:, None] ** (force_order + 1)).sum(axis=0)
    return out


def naive_unit_field(occupancy: np.ndarray, force_order: int = 3) -> np.ndarray:
    """Unit version of :func:`naive_raw_field` (zero vectors stay zero)."""
    raw = naive_raw_field(occupancy, force_order)
    norm = np.linalg.norm(raw, axis=-1, keepdims=True)
    return np.divide(raw, norm, out=np.zeros_like(raw), where=norm > 0)


def _trilinear_cell(corners: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Trilinear interpolant of a (2, 2, 2, 3) cell at local points t (K, 3) (x, y, z)."""
    out = np.zeros((t.shape[0], 3))
    for dz, dy, dx in itertools.product((0, 1), repeat=3):
        w = (
            (t[:, 0] if dx else 1 - t[:, 0])
            * (t[:, 1] if dy else 1 - t[:, 1])
            * (t[:, 2] if dz else 1 - t[:, 2])
        )
        out += w[:, None] * corners[dz, dy, dx][None, :]
    return out


def naive_critical_points(
    vectors: np.ndarray, inside: np.ndarray, samples: int = 33, tol: float = 0.05
) -> np.ndarray:
    """Zeros of the trilinear field by brute force: a fine lattice in every inside cell.

    A cell (all 8 corners inside) reports the lattice point of least ``|F|`` when that
    is below ``tol`` and is not on the cell's far faces (those belong to the next cell).

    Returns
    -------
    (K, 3) float64 voxel-space ``(x, y, z)`` points, sorted lexicographically by (z, y, x).
    """
    nz, ny, nx = inside.shape
    g = np.linspace(0.0, 1.0, samples)
    t = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    found = []
    for z in range(nz - 1):
        for y in range(ny - 1):
            for x in range(nx - 1):
                if not inside[z : z + 2, y : y + 2, x : x + 2].all():
                    continue
                f = _trilinear_cell(vectors[z : z + 2, y : y + 2, x : x + 2], t)
                m = np.linalg.norm(f, axis=1)
                i = int(np.argmin(m))
                if m[i] < tol and (t[i] < 1.0).all():
                    found.append((x + t[i, 0], y + t[i, 1], z + t[i, 2]))
    found.sort(key=lambda p: (p[2], p[1], p[0]))
    return np.asarray(found, dtype=np.float64).reshape(-1, 3)
