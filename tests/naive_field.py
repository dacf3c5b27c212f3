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


# --------------------------------------------------------------------------- shapes
# Known-answer volumes (bool [z, y, x]) for the field and skeleton tests.


def _points(shape: tuple[int, int, int]) -> np.ndarray:
    z, y, x = np.mgrid[: shape[0], : shape[1], : shape[2]].astype(np.float64)
    return np.stack([x, y, z], axis=-1)


def tube(shape, a, b, r: float) -> np.ndarray:
    """Capsule of radius ``r`` around the segment a-b (voxel ``(x, y, z)``)."""
    p = _points(shape)
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1) <= r


def cylinder(length: int = 40, r: float = 5.0, pad: int = 2) -> tuple[np.ndarray, tuple]:
    """Flat-ended cylinder along z; returns (occupancy, (axis x, axis y, z0, z1))."""
    n = int(2 * r + 2 * pad + 1)
    p = _points((length + 2 * pad, n, n))
    c = (n - 1) / 2
    occ = ((p[..., 0] - c) ** 2 + (p[..., 1] - c) ** 2 <= r * r) & (p[..., 2] >= pad)
    occ &= p[..., 2] < pad + length
    return occ, (c, c, pad, pad + length - 1)


def box(a: int = 30, b: int = 16, c: int = 10, pad: int = 2) -> np.ndarray:
    occ = np.zeros((a + 2 * pad, b + 2 * pad, c + 2 * pad), dtype=bool)
    occ[pad : pad + a, pad : pad + b, pad : pad + c] = True
    return occ


def l_shape(r: float = 4.0) -> np.ndarray:
    s = (44, 14, 34)
    return tube(s, (6, 7, 6), (6, 7, 38), r) | tube(s, (6, 7, 6), (28, 7, 6), r)


def t_shape(r: float = 4.0) -> np.ndarray:
    s = (40, 14, 50)
    return tube(s, (25, 7, 5), (25, 7, 30), r) | tube(s, (5, 7, 30), (45, 7, 30), r)


def x_shape(r: float = 4.0) -> np.ndarray:
    s = (50, 14, 50)
    return tube(s, (25, 7, 5), (25, 7, 45), r) | tube(s, (5, 7, 25), (45, 7, 25), r)


def torus(big: float = 14.0, small: float = 4.5) -> np.ndarray:
    n = int(2 * (big + small) + 5)
    h = int(2 * small + 5)
    p = _points((h, n, n))
    c, cz = (n - 1) / 2, (h - 1) / 2
    q = np.hypot(p[..., 0] - c, p[..., 1] - c) - big
    return q * q + (p[..., 2] - cz) ** 2 <= small * small


def sphere(r: float = 8.0) -> np.ndarray:
    n = int(2 * r + 5)
    p = _points((n, n, n))
    c = (n - 1) / 2 + np.array([0.3, 0.2, -0.1])  # off the voxel lattice: no exact zeros
    return np.linalg.norm(p - c, axis=-1) <= r


def random_blob(shape, seed: int, fill: float = 0.5) -> np.ndarray:
    """A smooth random blob (thresholded low-pass noise), fixed seed."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftn(rng.normal(size=shape))
    k = np.sqrt(
        sum(
            g**2
            for g in np.meshgrid(
                *[np.fft.fftfreq(n) for n in shape[:-1]], np.fft.rfftfreq(shape[-1]), indexing="ij"
            )
        )
    )
    smooth = np.fft.irfftn(f * np.exp(-((k / 0.12) ** 2)), s=shape, axes=(0, 1, 2))
    return smooth > np.quantile(smooth, 1.0 - fill)
