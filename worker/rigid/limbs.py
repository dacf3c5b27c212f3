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
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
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
    _, first = np.unique(key, axis=0, return_index=True)
    return pts[np.sort(first)]


def arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative arc length ``(M,)`` along a ``(M, 3)`` path."""
    if len(path) < 2:
        return np.zeros(len(path))
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def radius_components(points: np.ndarray, radius: float) -> np.ndarray:
    """Connected-component label ``(N,)`` of the graph joining points closer than ``radius``."""
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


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


def _near(points: np.ndarray, path: np.ndarray, radius: float) -> np.ndarray:
    """Mask of points within ``radius`` of any point of ``path``."""
    if len(path) == 0:
        return np.zeros(len(points), dtype=bool)
    d, _ = cKDTree(path).query(points, k=1)
    return d < radius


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
    def __init__(self, points: np.ndarray, nbrs: Neighbours, goal: int, spacing: float):
        self.points, self.nbrs, self.goal = points, nbrs, goal
        self.spacing = spacing
        self.dist_range = (1.6 * spacing, nbrs.radius)
        self._pairs: np.ndarray | None = None
        self._weights = np.zeros(0)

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

        n = len(self.points)
        if self._pairs is None:
            rows = np.repeat(np.arange(n), self.nbrs.idx.shape[1])
            cols = self.nbrs.idx.ravel()
            d = self.nbrs.dist.ravel()
            ok = cols >= 0
            w = d[ok] * (1.0 + (d[ok] / (3.0 * self.spacing)) ** 2)
            self._pairs = np.column_stack([rows[ok], cols[ok]])
            self._weights = w + 1e-9
        pairs, w = self._pairs, self._weights
        if blocked is not None:
            keep = ~(blocked[pairs[:, 0]] | blocked[pairs[:, 1]])
            pairs, w = pairs[keep], w[keep]
        if len(pairs) == 0:
            return np.zeros(0, np.int64)
        g = coo_matrix((w, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
        dist, pred = dijkstra(g, directed=False, indices=start, return_predecessors=True)
        if not np.isfinite(dist[self.goal]):
            return np.zeros(0, np.int64)
        path = [self.goal]
        while path[-1] != start:
            path.append(int(pred[path[-1]]))
        return np.asarray(path[::-1], dtype=np.int64)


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
            arm_link = _Linker(pts, nbrs, int(spine.indices[k]), spacing)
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
    rows = np.repeat(np.arange(n), nbrs.idx.shape[1])
    cols = nbrs.idx.ravel()
    d = nbrs.dist.ravel()
    ok = cols >= 0
    w = d[ok] * (1.0 + (d[ok] / (3.0 * spacing)) ** 2) + 1e-9
    g = coo_matrix((w, (rows[ok], cols[ok])), shape=(n, n)).tocsr()
    cost, pred = dijkstra(g, directed=False, indices=int(source), return_predecessors=True)
    arc = np.full(n, np.inf)
    arc[source] = 0.0
    for i in np.argsort(cost, kind="stable"):
        p = pred[i]
        if np.isfinite(cost[i]) and p >= 0:
            arc[i] = arc[p] + float(np.linalg.norm(points[i] - points[p]))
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
    cand = []
    for i in np.flatnonzero(finite & (a >= min_share * a.max())):
        nb = tree.query_ball_point(pts[i], radius)
        if a[i] >= max(a[j] for j in nb):
            cand.append(int(i))
    cand.sort(key=lambda i: -a[i])
    kept: list[int] = []
    for i in cand:
        if all(np.linalg.norm(pts[i] - pts[j]) >= apart for j in kept):
            kept.append(i)
    return np.asarray(kept, dtype=np.int64)
