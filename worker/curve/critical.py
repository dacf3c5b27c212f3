"""Critical points of the repulsive field and their kinds (ALGORITHM.md section 3).

A cell (8 neighbouring voxel centres) whose corners are all inside and over whose
corners each of ``fx``, ``fy``, ``fz`` changes sign may hold a zero of the trilinear
interpolant.  It is located by subdividing the cell (keeping the octant where all three
components still change sign), then refined by Newton's method on the trilinear
interpolant, at most one per cell.  The Jacobian's eigenvalues give the kind:
all real parts negative -> attracting, all positive -> repelling, mixed -> saddle.

Positions are voxel-space ``(x, y, z)`` (voxel ``[iz, iy, ix]`` centred at
``(ix, iy, iz)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hullskel.worker.curve.trilinear import cell_value_and_jacobian
from numba import njit

ATTRACTING = 0
REPELLING = 1
SADDLE = 2
#: Names of the kinds, indexed by code.
KIND_NAMES = ("attracting", "repelling", "saddle")


@dataclass(frozen=True)
class CriticalPoints:
    """Zeros of the field with their linearisation.

    Attributes
    ----------
    positions : (K, 3) float64
        Voxel-space ``(x, y, z)``.
    kinds : (K,) int8
        ``ATTRACTING``, ``REPELLING`` or ``SADDLE``.
    eigenvalues : (K, 3) complex128
        Of the Jacobian (per voxel), sorted by descending real part.
    eigenvectors : (K, 3, 3) complex128
        ``eigenvectors[k, :, j]`` belongs to ``eigenvalues[k, j]``; unit, ``(x, y, z)``.
    """

    positions: np.ndarray
    kinds: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def of_kind(self, kind: int) -> np.ndarray:
        """Indices of the points of one kind, ascending."""
        return np.flatnonzero(self.kinds == kind)

    def outgoing_directions(self, k: int) -> list[np.ndarray]:
        """Unit ``(x, y, z)`` eigenvectors of positive real eigenvalue (saddle exits), both signs."""
        out = []
        for j in range(3):
            if self.eigenvalues[k, j].real > 0:
                v = np.real(self.eigenvectors[k, :, j])
                n = np.linalg.norm(v)
                if n > 0:
                    out.extend((v / n, -v / n))
        return out


@njit(cache=True)
def candidate_cells(vectors: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Cells with all corners inside where every component changes sign.

    Parameters
    ----------
    vectors : (nz, ny, nx, 3) float field ``(fx, fy, fz)``.
    inside : (nz, ny, nx) bool.

    Returns
    -------
    (K, 3) int64 lower corners ``(iz, iy, ix)``, C order.
    """
    nz, ny, nx = inside.shape
    out = []
    for z in range(nz - 1):
        for y in range(ny - 1):
            for x in range(nx - 1):
                if not inside[z, y, x]:  # most of the grid: one read instead of eight
                    continue
                ok = True
                for dz in range(2):
                    for dy in range(2):
                        for dx in range(2):
                            ok = ok and inside[z + dz, y + dy, x + dx]
                if not ok:
                    continue
                for c in range(3):
                    lo = np.inf
                    hi = -np.inf
                    for dz in range(2):
                        for dy in range(2):
                            for dx in range(2):
                                v = vectors[z + dz, y + dy, x + dx, c]
                                lo = min(lo, v)
                                hi = max(hi, v)
                    ok = ok and lo <= 0.0 <= hi
                if ok:
                    out.append((z, y, x))
    cells = np.zeros((len(out), 3), dtype=np.int64)
    for i in range(len(out)):
        cells[i, 0], cells[i, 1], cells[i, 2] = out[i]
    return cells


@njit(cache=True, inline="always")
def _cell_value(corners: np.ndarray, tx: float, ty: float, tz: float):
    """Trilinear interpolant of a (2, 2, 2, 3) cell at local ``(tx, ty, tz)``, no allocation."""
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    for dz in range(2):
        wz = tz if dz else 1.0 - tz
        for dy in range(2):
            wy = ty if dy else 1.0 - ty
            for dx in range(2):
                w = (tx if dx else 1.0 - tx) * wy * wz
                f0 += w * corners[dz, dy, dx, 0]
                f1 += w * corners[dz, dy, dx, 1]
                f2 += w * corners[dz, dy, dx, 2]
    return f0, f1, f2


@njit(cache=True)
def _straddles(corners: np.ndarray, x0: float, y0: float, z0: float, h: float):
    """Whether every component changes sign over a sub-cube, and ``|F|`` at its centre."""
    lo0 = lo1 = lo2 = np.inf
    hi0 = hi1 = hi2 = -np.inf
    for dz in range(2):
        for dy in range(2):
            for dx in range(2):
                a, b, c = _cell_value(corners, x0 + dx * h, y0 + dy * h, z0 + dz * h)
                lo0, hi0 = min(lo0, a), max(hi0, a)
                lo1, hi1 = min(lo1, b), max(hi1, b)
                lo2, hi2 = min(lo2, c), max(hi2, c)
    ok = lo0 <= 0 <= hi0 and lo1 <= 0 <= hi1 and lo2 <= 0 <= hi2
    a, b, c = _cell_value(corners, x0 + h / 2, y0 + h / 2, z0 + h / 2)
    return ok, np.sqrt(a * a + b * b + c * c)


@njit(cache=True)
def _solve3(a: np.ndarray, b: np.ndarray):
    """Solve the 3x3 system ``a x = b`` by Cramer's rule (no LAPACK call per Newton step)."""
    c0 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c1 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c2 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c0 + a[0, 1] * c1 + a[0, 2] * c2
    x = np.zeros(3)
    if abs(det) < 1e-12:
        return False, x
    inv = 1.0 / det
    x[0] = (
        b[0] * c0
        + a[0, 1] * (b[2] * a[1, 2] - b[1] * a[2, 2])
        + a[0, 2] * (b[1] * a[2, 1] - b[2] * a[1, 1])
    ) * inv
    x[1] = (
        a[0, 0] * (b[1] * a[2, 2] - b[2] * a[1, 2])
        + b[0] * c1
        + a[0, 2] * (b[2] * a[1, 0] - b[1] * a[2, 0])
    ) * inv
    x[2] = (
        a[0, 0] * (b[2] * a[1, 1] - b[1] * a[2, 1])
        + a[0, 1] * (b[1] * a[2, 0] - b[2] * a[1, 0])
        + b[0] * c2
    ) * inv
    return True, x


@njit(cache=True)
def _locate_in_cell(corners: np.ndarray, depth: int, iters: int, tol: float):
    """Zero of one cell's trilinear interpolant: subdivision, then Newton.

    Returns ``(found, t (3,), jac (3, 3))`` with ``t`` local ``(x, y, z)`` in [0, 1]
    (up to 1e-3).
    """
    x0 = y0 = z0 = 0.0
    h = 1.0
    for _ in range(depth):
        h2 = h / 2
        best = np.inf
        bx, by, bz = x0, y0, z0
        for dz in range(2):
            for dy in range(2):
                for dx in range(2):
                    sx, sy, sz = x0 + dx * h2, y0 + dy * h2, z0 + dz * h2
                    ok, m = _straddles(corners, sx, sy, sz, h2)
                    if ok and m < best:
                        best = m
                        bx, by, bz = sx, sy, sz
        if best == np.inf:
            break  # no octant keeps all three sign changes: Newton from here
        x0, y0, z0 = bx, by, bz
        h = h2
    t = np.array([x0 + h / 2, y0 + h / 2, z0 + h / 2])
    v, jac = cell_value_and_jacobian(corners, t[0], t[1], t[2])
    for _ in range(iters):
        if np.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) < tol:
            break
        ok, step = _solve3(jac, v)
        if not ok:
            return False, t, jac
        t = t - step
        for c in range(3):  # a zero far outside belongs to another cell (or none)
            t[c] = min(max(t[c], -0.5), 1.5)
        v, jac = cell_value_and_jacobian(corners, t[0], t[1], t[2])
    ok = np.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2) < tol
    for c in range(3):
        # zeros on a shared face (symmetry planes put them there) may land a hair
        # outside either cell; both accept them and the caller merges duplicates
        ok = ok and -1e-3 <= t[c] <= 1.0 + 1e-3
    return ok, t, jac


@njit(cache=True)
def _locate_all(vectors, cells, depth, iters, tol):
    """Run :func:`_locate_in_cell` on every candidate; returns positions, jacobians, mask."""
    k = cells.shape[0]
    pos = np.zeros((k, 3))
    jacs = np.zeros((k, 3, 3))
    found = np.zeros(k, dtype=np.bool_)
    corners = np.zeros((2, 2, 2, 3))
    for i in range(k):
        z, y, x = cells[i, 0], cells[i, 1], cells[i, 2]
        for dz in range(2):
            for dy in range(2):
                for dx in range(2):
                    for c in range(3):
                        corners[dz, dy, dx, c] = vectors[z + dz, y + dy, x + dx, c]
        ok, t, jac = _locate_in_cell(corners, depth, iters, tol)
        if ok:
            found[i] = True
            pos[i, 0] = x + t[0]
            pos[i, 1] = y + t[1]
            pos[i, 2] = z + t[2]
            jacs[i] = jac
    return pos, jacs, found


def classify(jacobian: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """Kind, eigenvalues (descending real part) and eigenvectors of one (3, 3) Jacobian."""
    kinds, w, v = classify_all(np.asarray(jacobian, dtype=np.float64)[None])
    return int(kinds[0]), w[0], v[0]


def classify_all(jacobians: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`classify` of a stack of (3, 3) Jacobians at once.

    One ``np.linalg.eig`` call over the stack (the same LAPACK routine per matrix, so the
    same values as one call each) instead of a Python-level call per point, which cost
    as much as locating the points.

    Parameters
    ----------
    jacobians : (K, 3, 3) float
        Per voxel.

    Returns
    -------
    kinds : (K,) int8
    eigenvalues : (K, 3) complex128
        Sorted by descending real part (stable).
    eigenvectors : (K, 3, 3) complex128
        ``eigenvectors[k, :, j]`` belongs to ``eigenvalues[k, j]``.
    """
    jac = np.asarray(jacobians, dtype=np.float64).reshape(-1, 3, 3)
    if len(jac) == 0:
        empty = np.zeros((0, 3), dtype=np.complex128)
        return np.zeros(0, dtype=np.int8), empty, np.zeros((0, 3, 3), dtype=np.complex128)
    w, v = np.linalg.eig(jac)
    order = np.argsort(-w.real, axis=1, kind="stable")
    w = np.take_along_axis(w, order, axis=1).astype(np.complex128)
    v = np.take_along_axis(v, order[:, None, :], axis=2).astype(np.complex128)
    kinds = np.full(len(jac), SADDLE, dtype=np.int8)
    kinds[np.all(w.real < 0, axis=1)] = ATTRACTING
    kinds[np.all(w.real > 0, axis=1)] = REPELLING
    return kinds, w, v


@njit(cache=True)
def _merge(pos: np.ndarray, merge_distance: float) -> np.ndarray:
    """Indices of the points (in order) farther than ``merge_distance`` from every
    earlier kept one: the greedy rule of :func:`critical_points`, compiled (in Python
    it was a ``np.linalg.norm`` call per pair, the stage's largest cost)."""
    k = pos.shape[0]
    keep = np.empty(k, dtype=np.int64)
    n = 0
    for i in range(k):
        ok = True
        for m in range(n):
            j = keep[m]
            d0 = pos[i, 0] - pos[j, 0]
            d1 = pos[i, 1] - pos[j, 1]
            d2 = pos[i, 2] - pos[j, 2]
            if np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < merge_distance:
                ok = False
                break
        if ok:
            keep[n] = i
            n += 1
    return keep[:n]


def critical_points(
    vectors: np.ndarray,
    inside: np.ndarray,
    merge_distance: float = 0.5,
    depth: int = 4,
    newton_iterations: int = 20,
    tol: float = 1e-6,
) -> CriticalPoints:
    """Critical points of a vector field sampled on voxel centres.

    Parameters
    ----------
    vectors : (nz, ny, nx, 3) float
        Field ``(fx, fy, fz)`` (unit or raw; the zeros are the same).
    inside : (nz, ny, nx) bool
        Where the field is defined; a cell counts only if all 8 corners are inside.
    merge_distance : float, voxels
        Zeros closer than this to an earlier one (C order of cells) are dropped: one
        zero on a shared cell face or corner is found from every cell that touches it.
    depth : int
        Octree subdivision levels before Newton (4 -> 1/16 voxel).
    newton_iterations : int
    tol : float
        ``|F|`` at which Newton stops (field units).

    Returns
    -------
    CriticalPoints
    """
    vec = np.ascontiguousarray(vectors)
    cells = candidate_cells(vec, np.asarray(inside, dtype=bool))
    pos, jacs, found = _locate_all(vec, cells, depth, newton_iterations, tol)
    pos, jacs = pos[found], jacs[found]
    keep = _merge(np.ascontiguousarray(pos), float(merge_distance))
    kinds, vals, vecs = classify_all(jacs[keep])
    return CriticalPoints(
        positions=pos[keep].reshape(-1, 3), kinds=kinds, eigenvalues=vals, eigenvectors=vecs
    )
