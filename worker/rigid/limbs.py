"""Segmenting the curve skeleton into spine, legs and arms (paper section 5.2.3).

- Legs: the lowest skeleton point is linked to the torso; the second leg starts from the
  lowest point left once the first leg's neighbourhood is removed, and may join the first
  leg's path anywhere above its mid-thigh (the legs meet at the pelvis, wherever the
  torso point lies).
- Spine: the highest remaining point is linked to the torso (head top -> torso), unless
  that point is a thin tip (a hand raised above the head) and a thick one, a head, stands
  high above the torso.
- Arms: with the spine and legs removed, the remaining points fall into clusters; in
  each, the point farthest from the spine is a wrist candidate; every candidate is linked
  to the torso (one that jumps a gap is linked to the chest instead, :data:`ARM_GOAL`)
  and the two longest paths are the arms.

A body that is not upright has no lowest or highest points to go by: the caller finds its
extremities from the shape (:func:`skeleton_tips` on the arc lengths of
:func:`geodesic_from`) and names the head and the feet (``starts``); ``up`` is then the
trunk's own axis.

Every path is returned root first (torso -- for a relinked arm the chest -- to extremity).
Distances are world units and scale with the subject's height ``height`` and the point spacing, never fixed numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from hullskel.worker.rigid.linking import LinkResult, Neighbours, adaptive_link, neighbours
from numba import njit
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree


def resample_polylines(polylines: list[np.ndarray], spacing: float) -> np.ndarray:
    """Skeleton points ``(N, 3)``: every polyline resampled at arc step ``spacing``,
    near-duplicates (closer than ``spacing / 2``) merged. Deterministic order."""
    chunks = []
    for pl in polylines:
        p = np.asarray(pl, dtype=np.float64).reshape(-1, 3)
        p = p[np.all(np.isfinite(p), axis=1)]
        if len(p) == 0:
            continue
        if len(p) == 1:
            chunks.append(p)
            continue
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        total = s[-1]
        if total <= 0:
            chunks.append(p[:1])
            continue
        m = max(int(np.ceil(total / spacing)), 1)
        t = np.linspace(0.0, total, m + 1)
        chunks.append(np.column_stack([np.interp(t, s, p[:, d]) for d in range(3)]))
    if not chunks:
        return np.zeros((0, 3))
    pts = np.concatenate(chunks)
    key = np.floor(pts / (0.5 * spacing)).astype(np.int64)
    # One int64 per cell instead of rows: the same first occurrences, without the slow
    # row-wise unique (a cell's number is injective on the key's bounding box).
    key = key - key.min(axis=0)
    span = key.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) < 2.0**62:
        _, first = np.unique(
            (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2], return_index=True
        )
    else:
        _, first = np.unique(key, axis=0, return_index=True)
    return pts[np.sort(first)]


def arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative arc length ``(M,)`` along a ``(M, 3)`` path."""
    if len(path) < 2:
        return np.zeros(len(path))
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


@njit(cache=True)
def _pair_components(n, pairs):
    """Component labels ``(n,)`` of the graph with edges ``pairs`` (E, 2), numbered by
    their lowest node (scipy's ``connected_components`` numbering): union-find."""
    parent = np.arange(n)
    for e in range(pairs.shape[0]):
        a = pairs[e, 0]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        b = pairs[e, 1]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            if a < b:
                parent[b] = a
            else:
                parent[a] = b
    labels = np.empty(n, np.int64)
    root_label = np.full(n, -1, np.int64)
    count = 0
    for i in range(n):
        r = i
        while parent[r] != r:
            r = parent[r]
        if root_label[r] < 0:
            root_label[r] = count
            count += 1
        labels[i] = root_label[r]
    return labels


def radius_components(points: np.ndarray, radius: float) -> np.ndarray:
    """Connected-component label ``(N,)`` of the graph joining points closer than ``radius``.

    Parameters
    ----------
    points : (N, 3) float
        Points, world units.
    radius : float
        Join distance, world units.

    Returns
    -------
    (N,) int64
        Labels 0, 1, ... numbered in the order of each component's first point.
    """
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    return _pair_components(n, np.ascontiguousarray(pairs, dtype=np.int64).reshape(-1, 2))


@dataclass
class Limb:
    """A linked limb: ``path`` (M, 3) world, root (torso) first; ``indices`` into the points."""

    name: str
    path: np.ndarray
    indices: np.ndarray
    tightness: float = 1.0
    linked: bool = True

    @property
    def length(self) -> float:
        return float(arc_length(self.path)[-1]) if len(self.path) > 1 else 0.0


@dataclass
class Segmentation:
    """Spine, two legs and up to two arms (not yet labelled left/right)."""

    points: np.ndarray
    torso_index: int
    spine: Limb | None
    legs: list[Limb]
    arms: list[Limb]
    warnings: list[str] = field(default_factory=list)


def _limb(name: str, points: np.ndarray, res: LinkResult) -> Limb:
    idx = res.path[::-1].copy()  # links run extremity -> torso; limbs are torso first
    return Limb(name, points[idx], idx, res.tightness, True)


@njit(cache=True)
def _within(points, path, radius):
    """Mask ``(N,)``: is some ``path`` point closer than ``radius`` to each of ``points``?

    The distance is ``sqrt((dx^2 + dy^2) + dz^2)``, summed in the order a k-d tree of the
    path sums it, so each answer is the one ``tree.query(points)[0] < radius`` gives.
    """
    n = points.shape[0]
    m = path.shape[0]
    out = np.zeros(n, np.bool_)
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = path[:, a].min()
        hi[a] = path[:, a].max()
    for i in range(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        # A point this far outside the path's box in one axis (a margin for the rounding)
        # has no path point within ``radius``.
        if (
            px < lo[0] - 1.01 * radius
            or px > hi[0] + 1.01 * radius
            or py < lo[1] - 1.01 * radius
            or py > hi[1] + 1.01 * radius
            or pz < lo[2] - 1.01 * radius
            or pz > hi[2] + 1.01 * radius
        ):
            continue
        for j in range(m):
            dx = px - path[j, 0]
            dy = py - path[j, 1]
            dz = pz - path[j, 2]
            if math.sqrt((dx * dx + dy * dy) + dz * dz) < radius:
                out[i] = True
                break
    return out


def _near(points: np.ndarray, path: np.ndarray, radius: float) -> np.ndarray:
    """Mask ``(N,)`` of ``points`` (N, 3) within ``radius`` (world units) of any point of
    ``path`` (M, 3)."""
    if len(path) == 0:
        return np.zeros(len(points), dtype=bool)
    return _within(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(path, dtype=np.float64),
        float(radius),
    )


#: A linked path longer than this many times its chord (plus a few point spacings) has
#: wandered through a tangle (loops round tunnels and phantom volumes); the geodesic
#: shortest path replaces it.
MAX_TORTUOSITY = 1.6
#: Arms are linked to the spine point this far (statures) from the torso point: the
#: chest, just below the shoulders (the neck is ~0.23 H).
ARM_GOAL = 0.18
#: Longest hop (statures) of an arm path linked to the torso before it is relinked to
#: the chest.
MAX_ARM_HOP = 0.06
#: A leg reaches from the torso point to the foot (~0.5 H); a shorter link is a stub.
LEG_MIN_LENGTH = 0.2
#: The cube (half-side, statures) whose occupied share tells a head from a hand: a head
#: (0.13 H tall, ANTHROPOMETRY.md) fills a 0.06 H cube around its skeleton; a hand or
#: forearm (0.04-0.05 H thick) fills a third of it.
HEAD_CUBE = 0.03
#: Share of that cube a head fills at least (dev frames of all families: 0.66-1.0 at the
#: 10th percentile) ...
HEAD_DENSITY = 0.6
#: ... and below which the highest skeleton point is a thin tip (a hand), not a head.
THIN_TIP = 0.5
#: A head lies at least this far (statures) above the torso point (0.35 H upright).
HEAD_ABOVE_TORSO = 0.2
#: Path length (statures) of a found leg, from its end, that the next leg may not use:
#: sole to mid-thigh (ankle 0.039 H + shank 0.246 H + half the thigh's 0.245 H,
#: ANTHROPOMETRY.md), short of the pelvis, where the legs' skeletons meet.
LEG_BLOCKED = 0.4


def _tips(points: np.ndarray, which: np.ndarray, radius: float) -> np.ndarray:
    """Mask over ``which`` (indices into ``points``) of the skeleton's free ends: points
    whose neighbours within ``radius`` all lie to one side (mean unit direction > 0.6)."""
    if len(which) == 0:
        return np.zeros(0, dtype=bool)
    tree = cKDTree(points)
    out = np.zeros(len(which), dtype=bool)
    for k, i in enumerate(which):
        nb = [j for j in tree.query_ball_point(points[i], radius) if j != i]
        if not nb:
            continue
        d = points[nb] - points[i]
        n = np.linalg.norm(d, axis=1, keepdims=True)
        out[k] = float(np.linalg.norm((d / np.maximum(n, 1e-12)).mean(axis=0))) > 0.6
    return out


def _max_hop(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).max()) if len(path) > 1 else 0.0


class _Linker:
    def __init__(
        self,
        points: np.ndarray,
        nbrs: Neighbours,
        goal: int,
        spacing: float,
        share: _Linker | None = None,
    ):
        self.points, self.nbrs, self.goal = points, nbrs, goal
        self.spacing = spacing
        self.dist_range = (1.6 * spacing, nbrs.radius)
        # A linker to another goal over the same neighbourhoods (``share``) searches the
        # same graph: one holder, built on the first geodesic either of them needs.
        self._graph: list[_HopGraph | None] = share._graph if share is not None else [None]

    def __call__(self, start: int, blocked: np.ndarray | None = None) -> LinkResult:
        if blocked is not None:
            blocked = blocked.copy()
            blocked[self.goal] = False
            blocked[start] = False
        res = adaptive_link(
            self.points, self.nbrs, start, self.goal, self.dist_range, blocked=blocked
        )
        chord = float(np.linalg.norm(self.points[start] - self.points[self.goal]))
        limit = MAX_TORTUOSITY * chord + 4.0 * self.spacing
        if res.ok and arc_length(self.points[res.path])[-1] <= limit:
            return res
        geo = self.geodesic(start, blocked)
        if len(geo) and (
            not res.ok or arc_length(self.points[geo])[-1] < arc_length(self.points[res.path])[-1]
        ):
            return LinkResult(geo, self.dist_range[1], math.pi, 1.0)
        return res

    def geodesic(self, start: int, blocked: np.ndarray | None) -> np.ndarray:
        """Shortest path ``(M,)`` start..goal over the linking neighbourhoods (Dijkstra);
        a hop of length d costs ``d (1 + (d / 3 spacings)^2)``, so gaps are crossed only
        where the skeleton has one."""
        from scipy.sparse.csgraph import dijkstra

        if self._graph[0] is None:
            self._graph[0] = _HopGraph.of(self.nbrs, self.spacing)
        g = self._graph[0].csr(blocked)
        if g is None:
            return np.zeros(0, np.int64)
        dist, pred = dijkstra(g, directed=False, indices=start, return_predecessors=True)
        if not np.isfinite(dist[self.goal]):
            return np.zeros(0, np.int64)
        path = [self.goal]
        while path[-1] != start:
            path.append(int(pred[path[-1]]))
        return np.asarray(path[::-1], dtype=np.int64)


@njit(cache=True)
def _sorted_hops(idx, dist, scale):
    """The hops ``i -> idx[i, j]`` (entries >= 0) of a neighbour table, sorted by row and
    then by column, and their costs ``d (1 + (d / scale)^2) + 1e-9`` (d = ``dist[i, j]``),
    computed term by term as numpy does: ``(rows, cols)`` int32 and ``w`` float64 (E,)."""
    n, k = idx.shape
    count = 0
    for i in range(n):
        for j in range(k):
            if idx[i, j] >= 0:
                count += 1
    rows = np.empty(count, np.int32)
    cols = np.empty(count, np.int32)
    w = np.empty(count, np.float64)
    e = 0
    for i in range(n):
        first = e
        for j in range(k):
            c = idx[i, j]
            if c < 0:
                continue
            d = dist[i, j]
            t = d / scale
            wc = d * (1.0 + t * t) + 1e-9
            # insertion into the row's run, kept sorted by column (a row holds <= k hops)
            m = e
            while m > first and cols[m - 1] > c:
                cols[m] = cols[m - 1]
                w[m] = w[m - 1]
                m -= 1
            cols[m] = c
            w[m] = wc
            rows[e] = i
            e += 1
    return rows, cols, w


@dataclass
class _HopGraph:
    """The linking neighbourhoods as a graph for Dijkstra: the hops ``rows`` -> ``cols``
    (E,) int32, sorted by row and then by column, and their costs ``w`` (E,).

    The order is the canonical one a COO matrix of the hops takes on its way to CSR
    (``tocsr`` sorts each row's columns), found once instead of per search, so that
    :meth:`csr` hands Dijkstra the very matrix the COO route built.
    """

    n: int
    rows: np.ndarray
    cols: np.ndarray
    w: np.ndarray

    @classmethod
    def of(cls, nbrs: Neighbours, spacing: float) -> _HopGraph:
        """The hops of ``nbrs`` (missing entries dropped); a hop of length d costs
        ``d (1 + (d / 3 spacing)^2) + 1e-9`` (world units; the 1e-9 keeps zero-length
        hops between duplicate points in the graph)."""
        rows, cols, w = _sorted_hops(
            np.ascontiguousarray(nbrs.idx, dtype=np.int64),
            np.ascontiguousarray(nbrs.dist, dtype=np.float64),
            3.0 * spacing,
        )
        return cls(len(nbrs.idx), rows, cols, w)

    def csr(self, blocked: np.ndarray | None = None) -> csr_matrix | None:
        """The ``(n, n)`` CSR matrix of the hops that touch no ``blocked`` point (None
        when there are none)."""
        rows, cols, w = self.rows, self.cols, self.w
        if blocked is not None:
            keep = ~(blocked[rows] | blocked[cols])
            rows, cols, w = rows[keep], cols[keep], w[keep]
        if len(rows) == 0:
            return None
        indptr = np.zeros(self.n + 1, np.int32)
        np.cumsum(np.bincount(rows, minlength=self.n), out=indptr[1:])
        return csr_matrix((w, cols, indptr), shape=(self.n, self.n))


def segment_skeleton(
    points: np.ndarray,
    torso_index: int,
    up: np.ndarray,
    height: float,
    spacing: float,
    density: np.ndarray | None = None,
    starts: dict[str, list[int]] | None = None,
) -> Segmentation:
    """Link legs, spine and arms of skeleton ``points`` (N, 3) to the torso point.

    ``height`` is the subject's (estimated) stature and ``spacing`` the point spacing,
    both world units. ``density`` (N,), optional, is the occupied share of a cube of
    half-side :data:`HEAD_CUBE` H around each point (:func:`hullskel.worker.rigid.torso.box_density`):
    it tells a head from a raised hand. ``starts``, optional, names the extremities found
    from the body's shape rather than from ``up`` (a body that is not upright):
    ``{"legs": [foot, foot], "spine": [head]}`` point indices, tried before the lowest and
    highest points. Limbs that cannot be linked are missing from the result (the caller
    decides what to do) and a warning says so.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    up = np.asarray(up, dtype=np.float64)
    starts_given = starts
    warnings: list[str] = []
    r_link = max(0.10 * height, 4.0 * spacing)
    nbrs = neighbours(pts, r_link)
    link = _Linker(pts, nbrs, torso_index, spacing)
    h = pts @ up
    rho = max(0.07 * height, 3.0 * spacing)  # about a limb's radius
    torso_pos = pts[torso_index]

    # Legs: lowest point, twice.
    legs: list[Limb] = []
    excluded = np.zeros(n, dtype=bool)  # lower parts of the legs found so far
    blocked = np.zeros(n, dtype=bool)  # what the next leg's link may not pass through
    for leg_no in range(2):
        cand = np.flatnonzero(~excluded & (h < h[torso_index]))
        order = cand[np.argsort(h[cand], kind="stable")]
        # The three lowest points, then the lowest point of each further piece of what is
        # left (a shadow or phantom blob at the floor can hold the lowest points and link
        # to nothing), until a path at least LEG_MIN_LENGTH * H long links.
        starts = list(order[:3])
        given = [i for i in (starts_given or {}).get("legs", [])[leg_no : leg_no + 1]]
        starts = [int(i) for i in given if not excluded[i]] + starts
        if len(cand) > 3:
            labels = radius_components(pts[cand], 2.5 * spacing)
            lowest = {}
            for i in np.argsort(h[cand], kind="stable"):
                lowest.setdefault(int(labels[i]), int(cand[i]))
            starts += [v for v in lowest.values() if v not in starts][:6]
        res = None
        for start in starts:
            r = link(int(start), blocked)
            if r.ok and len(r.path) >= 3 and arc_length(pts[r.path])[-1] >= LEG_MIN_LENGTH * height:
                res = r
                break
        if res is None:
            warnings.append(f"leg {leg_no + 1}: no lower extremity could be linked to the torso")
            continue
        limb = _limb(f"leg{leg_no}", pts, res)
        legs.append(limb)
        s = arc_length(limb.path)
        # No second leg starts on the first below the pelvis (the torso end's 30 % of a
        # leg path runs up the trunk) ...
        excluded |= _near(pts, limb.path[s >= 0.3 * s[-1]], rho)
        excluded[torso_index] = False
        # ... but its link must reach the pelvis past the first leg, so only the first
        # leg's distal part is blocked to it: LEG_BLOCKED * H of path from its end (sole
        # to mid-thigh), never the junction, wherever the torso point lies.
        blocked |= _near(pts, limb.path[s >= s[-1] - LEG_BLOCKED * height], rho)
        blocked[torso_index] = False

    # Spine: highest point not on a leg -- unless that point is thin (a hand raised above
    # the head) and a thick one (a head, HEAD_DENSITY of its cube full) stands high above
    # the torso: the head is the spine's end.
    spine = None
    cand = np.flatnonzero(~excluded)
    cand = cand[h[cand] > h[torso_index]]
    starts = list(cand[np.argsort(-h[cand], kind="stable")][:3])
    if density is not None and len(starts) and density[starts[0]] < THIN_TIP:
        high = cand[(h[cand] > h[torso_index] + HEAD_ABOVE_TORSO * height)]
        thick = high[density[high] >= HEAD_DENSITY]
        thick = thick[_tips(pts, thick, 3.0 * spacing)]
        if len(thick):
            starts.insert(0, int(thick[np.argmax(h[thick])]))
    given = [int(i) for i in (starts_given or {}).get("spine", []) if not excluded[i]]
    starts = given + starts
    for start in starts:
        r = link(int(start), excluded)
        if r.ok and len(r.path) >= 2:
            spine = _limb("spine", pts, r)
            break
    if spine is None:
        warnings.append("spine: no upper extremity could be linked to the torso")

    # Arms: clusters of what is left, farthest point from the spine in each.
    arms: list[Limb] = []
    rest = ~excluded
    for limb in legs:
        rest &= ~_near(pts, limb.path, rho)
    spine_path = spine.path if spine is not None else torso_pos[None]
    rest &= ~_near(pts, spine_path, rho)
    rest_idx = np.flatnonzero(rest)
    if len(rest_idx):
        labels = radius_components(pts[rest_idx], 2.5 * spacing)
        d_spine, _ = cKDTree(spine_path).query(pts[rest_idx], k=1)
        cands = []
        for lab in np.unique(labels):
            members = np.flatnonzero(labels == lab)
            best = members[np.argmax(d_spine[members])]
            if d_spine[best] < 0.12 * height:
                continue  # a bump on the trunk, not a limb
            cands.append((-d_spine[best], int(rest_idx[best]), int(lab)))
        cands.sort()
        found = []
        # Arms hang from the upper spine: an arm linked to the torso across a gap (a hand
        # near the hip jumping onto the trunk) is linked again to the spine point
        # ARM_GOAL * H above the torso, which makes it come in through the shoulder.
        arm_link = link
        if spine is not None:
            d_up = np.linalg.norm(spine.path - torso_pos, axis=1)
            k = (
                int(np.argmax(d_up >= ARM_GOAL * height))
                if (d_up >= ARM_GOAL * height).any()
                else len(d_up) - 1
            )
            arm_link = _Linker(pts, nbrs, int(spine.indices[k]), spacing, share=link)
        for _, start, lab in cands[:6]:
            r = link(start, excluded)
            if arm_link is not link and r.ok and _max_hop(pts[r.path]) > MAX_ARM_HOP * height:
                r2 = arm_link(start, excluded)
                r = r2 if r2.ok else r
            if r.ok:
                limb = _limb("arm", pts, r)
                found.append((limb.length, lab, limb))
        found.sort(key=lambda x: -x[0])
        used_labels: set[int] = set()
        for _, lab, limb in found:
            if lab in used_labels:
                continue
            if arms and np.linalg.norm(limb.path[-1] - arms[0].path[-1]) < 2 * rho:
                continue
            arms.append(limb)
            used_labels.add(lab)
            if len(arms) == 2:
                break
    if len(arms) < 2:
        warnings.append(f"arms: {len(arms)} of 2 upper limbs found on the skeleton")
    return Segmentation(pts, torso_index, spine, legs, arms, warnings)


def cut_at_junction(arm: Limb, spine: np.ndarray, radius: float) -> tuple[np.ndarray, int]:
    """The part of an arm path beyond its junction J with the spine: ``(path J..end, j)``.

    J is the last point of the run, from the root outwards, that stays within ``radius``
    of the spine path (a hand touching the hip later on does not count).
    """
    if len(spine) == 0 or len(arm.path) < 2:
        return arm.path, 0
    d, _ = cKDTree(spine).query(arm.path, k=1)
    off = np.flatnonzero(d >= radius)
    j = int(off[0]) - 1 if len(off) else len(arm.path) - 2
    j = min(max(j, 0), len(arm.path) - 2)
    return arm.path[j:], j


def unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 and math.isfinite(n) else np.zeros_like(v)


def geodesic_from(
    points: np.ndarray, nbrs: Neighbours, spacing: float, source: int
) -> tuple[np.ndarray, np.ndarray]:
    """Arc length ``(N,)`` (world) from ``source`` along the skeleton to every point, and
    the shortest-path predecessors ``(N,)`` (-1 at the source and where unreachable).

    The paths are the linker's geodesics (:meth:`_Linker.geodesic`: a hop of length d costs
    ``d (1 + (d / 3 spacings)^2)``, so gaps are crossed only where the skeleton has one);
    the arc length is measured along them, unreachable points get ``inf``.
    """
    from scipy.sparse.csgraph import dijkstra

    n = len(points)
    g = _HopGraph.of(nbrs, spacing).csr()
    if g is None:  # no hops: only the source is reached
        g = csr_matrix((n, n))
    cost, pred = dijkstra(g, directed=False, indices=int(source), return_predecessors=True)
    arc = np.full(n, np.inf)
    arc[source] = 0.0
    # Hop lengths as ``np.linalg.norm`` of one hop gives them (``sqrt(v.dot(v))``, the
    # BLAS dot whose rounding a row-wise norm need not share), without its call overhead;
    # the hops are summed in order of cost, each point after its predecessor.
    pts = np.asarray(points, dtype=np.float64)
    reached = np.flatnonzero(np.isfinite(cost) & (pred >= 0))
    hop = pts[reached] - pts[pred[reached]]
    length = np.full(n, np.nan)
    length[reached] = [math.sqrt(v.dot(v)) for v in hop]
    for i in np.argsort(cost, kind="stable"):
        p = pred[i]
        if p >= 0 and np.isfinite(cost[i]):
            arc[i] = arc[p] + length[i]
    pred = np.where(pred < 0, -1, pred).astype(np.int64)
    return arc, pred


def skeleton_tips(
    points: np.ndarray, arc: np.ndarray, radius: float, apart: float, min_share: float = 0.3
) -> np.ndarray:
    """The skeleton's extremities, orientation-free: indices ``(T,)`` of the points farthest
    along the skeleton from a root in their neighbourhood.

    A point is a tip when no point within ``radius`` (world) lies farther along the skeleton
    (``arc``, :func:`geodesic_from` from a trunk point); tips closer than ``apart`` to a
    farther one (a hand's fork) and those nearer the root than ``min_share`` of the farthest
    (bumps on the trunk) are dropped. Sorted farthest first.
    """
    pts = np.asarray(points, dtype=np.float64)
    finite = np.isfinite(arc)
    if not finite.any():
        return np.zeros(0, np.int64)
    a = np.where(finite, arc, -np.inf)
    tree = cKDTree(pts)
    which = np.flatnonzero(finite & (a >= min_share * a.max()))
    cand = []
    if len(which):
        # one ball query for all candidates; each ball holds its own centre, so none is
        # empty, and the largest arc length of each is a segment maximum
        balls = tree.query_ball_point(pts[which], radius)
        sizes = np.array([len(b) for b in balls])
        flat = np.concatenate([np.asarray(b, dtype=np.int64) for b in balls])
        top = np.maximum.reduceat(a[flat], np.concatenate([[0], np.cumsum(sizes)[:-1]]))
        cand = [int(i) for i in which[a[which] >= top]]
    cand.sort(key=lambda i: -a[i])
    kept: list[int] = []
    for i in cand:
        if all(np.linalg.norm(pts[i] - pts[j]) >= apart for j in kept):
            kept.append(i)
    return np.asarray(kept, dtype=np.int64)
