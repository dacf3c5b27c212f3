"""Slow, obviously-correct twins of the rigid stage's kernels (tests only)."""

from __future__ import annotations

import math

import numpy as np


def link_dfs(points, start, goal, dist_thr, ang_thr, blocked=None, back=3):
    """Section 5.2.2 by the letter: a stack, closest admissible neighbour first, brute force."""
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    used = np.zeros(n, bool) if blocked is None else np.array(blocked, bool)
    used[goal] = False
    if start == goal:
        return [start]
    used[start] = True
    stack = [start]
    cos_thr = math.cos(ang_thr)
    while stack:
        b = stack[-1]
        a = stack[-1 - back] if len(stack) > back else stack[0]
        ab = pts[b] - pts[a]
        d = np.linalg.norm(pts - pts[b], axis=1)
        order = sorted(range(n), key=lambda j: (d[j], j))
        nxt = None
        for c in order:
            if c == b:
                continue
            if d[c] >= dist_thr:
                break
            if c == goal:
                nxt = c
                break
            if used[c]:
                continue
            bc = pts[c] - pts[b]
            na, nc = np.linalg.norm(ab), np.linalg.norm(bc)
            if na > 0 and nc > 0 and ab @ bc / (na * nc) < cos_thr:
                continue
            nxt = c
            break
        if nxt == goal:
            return stack + [goal]
        if nxt is None:
            stack.pop()
        else:
            used[nxt] = True
            stack.append(nxt)
    return []


def step_along(path, origin, length):
    """First point of ``path`` at distance ``length`` from ``origin``, by fine subdivision."""
    p = np.asarray(path, float)
    for i in range(1, len(p)):
        for t in np.linspace(0, 1, 20001):
            q = p[i - 1] + t * (p[i] - p[i - 1])
            if np.linalg.norm(q - origin) >= length:
                return q
    return p[-1]


def occupied_xyz(occ):
    """(x, y, z) of every occupied voxel, one voxel at a time in C order, as floats."""
    nz, ny, nx = occ.shape
    out = [(x, y, z) for z in range(nz) for y in range(ny) for x in range(nx) if occ[z, y, x]]
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def boundary_voxels(occ):
    """(x, y, z) of the occupied voxels with a 6-neighbour that is empty or off the grid."""
    nz, ny, nx = occ.shape

    def filled(z, y, x):
        return 0 <= z < nz and 0 <= y < ny and 0 <= x < nx and bool(occ[z, y, x])

    out = []
    for x, y, z in occupied_xyz(occ).astype(int):
        steps = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
        if not all(filled(z + a, y + b, x + c) for a, b, c in steps):
            out.append((x, y, z))
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def surface_distance(occ, origin, voxel_size, points):
    """Distance from each point to every boundary voxel centre, smallest kept (brute force)."""
    bnd = boundary_voxels(occ)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(bnd) == 0:
        return np.zeros(len(pts))
    q = (pts - np.asarray(origin, dtype=np.float64)) / voxel_size
    out = []
    for p in q:
        d = p[None] - bnd
        out.append(np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]).min())
    return np.array(out) * float(voxel_size)


def box_count(occ, z0, z1, y0, y1, x0, x1):
    """Occupied voxels of the box ``[z0, z1) x [y0, y1) x [x0, x1)``, counted one by one
    (indices off the grid count as empty)."""
    nz, ny, nx = occ.shape
    return sum(
        bool(occ[z, y, x])
        for z in range(z0, z1)
        for y in range(y0, y1)
        for x in range(x0, x1)
        if 0 <= z < nz and 0 <= y < ny and 0 <= x < nx
    )


def voxels_near(occ, origin, voxel_size, centre, radius):
    """World centres of the occupied voxels whose index lies in the cube's index bounds."""
    lo = np.floor((centre - radius - origin) / voxel_size).astype(int)
    hi = np.ceil((centre + radius - origin) / voxel_size).astype(int) + 1
    out = [
        origin + voxel_size * np.array([x, y, z], dtype=np.float64)
        for x, y, z in occupied_xyz(occ).astype(int)
        if all(lo[a] <= v < hi[a] for a, v in enumerate((x, y, z)))
    ]
    # occupied_xyz runs in C order (z slowest), as the fast version must
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def components(n, pairs):
    """Connected-component labels by breadth-first search, numbered by lowest member."""
    adj = [[] for _ in range(n)]
    for a, b in np.asarray(pairs, dtype=int).reshape(-1, 2):
        adj[a].append(b)
        adj[b].append(a)
    labels = [-1] * n
    count = 0
    for s in range(n):
        if labels[s] >= 0:
            continue
        labels[s] = count
        queue = [s]
        while queue:
            v = queue.pop()
            for u in adj[v]:
                if labels[u] < 0:
                    labels[u] = count
                    queue.append(u)
        count += 1
    return np.array(labels, dtype=np.int64)


def near(points, path, radius):
    """Is any path point closer than ``radius`` to each point (every pair measured)?"""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    path = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(pts), bool)
    for i, p in enumerate(pts):
        d = p[None] - path
        out[i] = bool(
            np.any(np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]) < radius)
        )
    return out


def hop_csr(nbrs, spacing):
    """The hop graph as a COO matrix of the neighbour table turned into CSR by scipy."""
    from scipy.sparse import coo_matrix

    n = len(nbrs.idx)
    rows = np.repeat(np.arange(n), nbrs.idx.shape[1])
    cols = nbrs.idx.ravel()
    d = nbrs.dist.ravel()
    ok = cols >= 0
    w = d[ok] * (1.0 + (d[ok] / (3.0 * spacing)) ** 2) + 1e-9
    return coo_matrix((w, (rows[ok], cols[ok])), shape=(n, n)).tocsr()


def unique_cells(pts, spacing):
    """Points kept by ``resample_polylines``' merge: first of each half-spacing cell."""
    key = np.floor(np.asarray(pts) / (0.5 * spacing)).astype(np.int64)
    seen, keep = set(), []
    for i, k in enumerate(map(tuple, key)):
        if k not in seen:
            seen.add(k)
            keep.append(i)
    return np.asarray(pts)[keep]


def arc_from_predecessors(points, pred, source):
    """Arc length to each point: its predecessor's plus the hop's norm, predecessor first
    (recursively from the source; unreachable points are inf)."""
    pts = np.asarray(points, dtype=np.float64)
    memo = {int(source): 0.0}

    def arc(i):
        if i in memo:
            return memo[i]
        chain = [i]
        while pred[chain[-1]] >= 0 and chain[-1] not in memo:
            chain.append(int(pred[chain[-1]]))
        if chain[-1] not in memo:
            for j in chain:
                memo[j] = np.inf
            return np.inf
        for j, p in zip(chain[-2::-1], chain[:0:-1], strict=True):
            memo[j] = memo[p] + float(np.linalg.norm(pts[j] - pts[p]))
        return memo[i]

    return np.array([arc(i) for i in range(len(pts))])


def tips(points, arc, radius, apart, min_share=0.3):
    """``skeleton_tips`` by the letter: every pair of points measured."""
    pts = np.asarray(points, dtype=np.float64)
    finite = np.isfinite(arc)
    if not finite.any():
        return np.zeros(0, np.int64)
    a = np.where(finite, arc, -np.inf)
    cand = []
    for i in range(len(pts)):
        if not finite[i] or a[i] < min_share * a.max():
            continue
        ball = np.linalg.norm(pts - pts[i], axis=1) <= radius
        if a[i] >= a[ball].max():
            cand.append(i)
    cand.sort(key=lambda i: -a[i])
    kept = []
    for i in cand:
        if all(np.linalg.norm(pts[i] - pts[j]) >= apart for j in kept):
            kept.append(i)
    return np.asarray(kept, dtype=np.int64)
