"""Curve skeleton by streamlines of the repulsive field (ALGORITHM.md sections 3-4).

- Core skeleton: from every saddle, along each eigenvector of positive eigenvalue in
  both directions, follow the normalised, trilinearly interpolated field (RK4, adaptive
  step) until an attracting point, another critical point or the existing skeleton.
- Level-2 skeleton: seeds at the lowest 26-neighbourhood minima of the unit field's
  divergence (sinks), farthest from the skeleton first, traced until they meet it.
- A trace that circles in place has found a sink the cell test missed (pinched or
  flat field); that point becomes a sink for the traces after it.
- The traces become a graph: nodes at critical points, seeds, free ends and junctions
  (where a trace met another), edges carrying their polylines.  Spurs are dropped
  (shorter than ``prune_length``, inside the inscribed ball at their junction, or
  twins ending beside a longer leaf), chains of degree-2 nodes merged, and components
  that the streamlines left apart joined by their shortest path through the volume.

Voxel space is ``(x, y, z)`` with voxel ``[iz, iy, ix]`` centred at ``(ix, iy, iz)``;
world = ``origin + voxel_size * voxel``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from hullskel.worker.curve._trace_kernels import (
    END_CRITICAL,
    END_EXIT,
    END_SKELETON,
    END_STALL,
    bridge_path,
    decimate_indices,
    divergence_minima,
    mark,
    nearest_distance,
    polyline_length,
    trace,
)
from hullskel.worker.curve.critical import ATTRACTING, SADDLE, CriticalPoints, critical_points
from hullskel.worker.curve.field import Field, repulsive_field


@dataclass(frozen=True)
class TraceParams:
    """Streamline and graph parameters (lengths in voxels).

    Attributes
    ----------
    step_min, step_max : float
        RK4 step bounds (pfSkel: 0.05 and 0.4).
    crit_radius : float
        A trace ends within this distance of a critical point.
    seed_percent : float
        Share (%) of the divergence minima kept as level-2 seeds, most negative first
        (pfSkel's ``perc``).
    max_seeds : int or None
        Cap on the number of seeds after ``seed_percent``.
    min_seeds : int
        At least this many minima are seeds (a tube has few distinct minima).
    seed_divergence : float
        Only minima below this divergence (per voxel) are seeds.  The unit field
        converging onto a sheet has divergence about -1 by central differences, onto a
        curve about -2, into a point about -3: -1.5 keeps curves, not medial sheets.
    seed_skip : float
        Seeds this close to the skeleton are not traced.
    prune_length : float
        Leaf edges shorter than this (from a junction) are dropped.
    prune_factor : float
        Leaf edges whose free end lies within ``prune_factor`` times the inscribed-ball
        radius at their other end are dropped too (they add no shape: a sphere's
        skeleton is its centre, not a radius).
    exit_prune_length : float
        Leaf edges that end where their streamline left the object are dropped when
        shorter than this.
    spacing : float
        Output polylines keep points at least this far apart (ends always kept).
    max_steps : int
        Per trace.
    """

    step_min: float = 0.05
    step_max: float = 0.4
    crit_radius: float = 0.6
    seed_percent: float = 40.0
    max_seeds: int | None = None
    min_seeds: int = 10
    seed_divergence: float = -1.5
    seed_skip: float = 2.0
    prune_length: float = 6.0
    prune_factor: float = 1.5
    exit_prune_length: float = 12.0
    spacing: float = 1.0
    max_steps: int = 4000


@dataclass
class CurveSkeleton:
    """The curve skeleton as a graph with world-space polylines.

    Attributes
    ----------
    nodes : (N, 3) float64
        World positions of the graph nodes (ends, junctions, isolated points).
    edges : (E, 2) int64
        Node indices; ``polylines[e]`` runs from ``nodes[edges[e, 0]]`` to
        ``nodes[edges[e, 1]]``.
    polylines : list of (M, 3) float64
        World coordinates, one per edge.
    nodes_voxel, polylines_voxel
        The same in voxel space ``(x, y, z)``.
    critical : CriticalPoints
        All critical points found (voxel space), for debugging.
    origin : (3,) float64
        World position of voxel [0, 0, 0]'s centre.
    voxel_size : float
    """

    nodes: np.ndarray
    edges: np.ndarray
    polylines: list[np.ndarray]
    nodes_voxel: np.ndarray
    polylines_voxel: list[np.ndarray]
    critical: CriticalPoints
    origin: np.ndarray
    voxel_size: float
    timings_s: dict[str, float] = field(default_factory=dict)

    def degrees(self) -> np.ndarray:
        """(N,) int64 number of edge ends at each node (a self-loop counts twice)."""
        return np.bincount(self.edges.ravel(), minlength=len(self.nodes)).astype(np.int64)

    def end_points(self) -> np.ndarray:
        """Indices of degree-1 nodes (free ends)."""
        return np.flatnonzero(self.degrees() == 1)

    def junctions(self) -> np.ndarray:
        """Indices of nodes of degree 3 or more."""
        return np.flatnonzero(self.degrees() >= 3)

    def n_components(self) -> int:
        """Connected components of the graph (an isolated node is one)."""
        parent = list(range(len(self.nodes)))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for a, b in self.edges:
            parent[root(int(a))] = root(int(b))
        return len({root(i) for i in range(len(self.nodes))})

    def points(self) -> np.ndarray:
        """(K, 3) float64 every polyline point and node, world."""
        parts = [self.nodes] + list(self.polylines)
        return np.concatenate(parts, axis=0) if parts else np.zeros((0, 3))

    def to_graph(self) -> dict[str, list]:
        """JSON-able graph: ``{"nodes": [[x, y, z], ...], "edges": [[a, b], ...]}`` (world)."""
        # ndarray.tolist: the same Python floats and ints as a float() / int() per value,
        # without the per-value calls (a few hundred points a frame)
        return {
            "nodes": np.asarray(self.nodes, dtype=np.float64).reshape(-1, 3).tolist(),
            "edges": np.asarray(self.edges, dtype=np.int64).reshape(-1, 2).tolist(),
        }

    def to_result(self) -> list[list[list[float]]]:
        """Polylines as nested lists ``[[x, y, z], ...]`` (API.md ``curve_skeleton``).

        An edgeless skeleton (a blob) is one single-point polyline per node.
        """
        if not self.polylines:
            return [[p] for p in np.asarray(self.nodes, dtype=np.float64).reshape(-1, 3).tolist()]
        return [
            np.asarray(line, dtype=np.float64).reshape(-1, 3).tolist() for line in self.polylines
        ]


@dataclass
class _Graph:
    """Mutable skeleton graph in voxel space used while building."""

    pos: list[np.ndarray]
    edges: dict[int, tuple[int, int, np.ndarray]]
    exits: set[int] = field(default_factory=set)  # free ends where a trace left the object

    def degree(self) -> dict[int, int]:
        deg = {i: 0 for i in range(len(self.pos))}
        for a, b, _ in self.edges.values():
            deg[a] += 1
            deg[b] += 1
        return deg

    def incident(self) -> dict[int, list[int]]:
        inc: dict[int, list[int]] = {i: [] for i in range(len(self.pos))}
        for e, (a, b, _) in sorted(self.edges.items()):
            inc[a].append(e)
            if b != a:
                inc[b].append(e)
        return inc


def level2_seeds(fld: Field, params: TraceParams) -> np.ndarray:
    """Level-2 seeds: the ``seed_percent``% lowest divergence minima, voxel ``(x, y, z)``.

    Returns ``(S, 3)`` float64 voxel-space points, most negative divergence first.
    """
    idx = divergence_minima(fld.divergence, fld.inside, float(params.seed_divergence))
    div = fld.divergence[idx[:, 0], idx[:, 1], idx[:, 2]]
    if idx.shape[0] == 0:
        return np.zeros((0, 3))
    order = np.argsort(div, kind="stable")
    keep = int(np.ceil(len(order) * params.seed_percent / 100.0))
    keep = max(keep, min(len(order), params.min_seeds))
    if params.max_seeds is not None:
        keep = min(keep, int(params.max_seeds))
    return idx[order[:keep]][:, ::-1].astype(np.float64)


def _polyline_length(p: np.ndarray) -> float:
    return float(polyline_length(np.ascontiguousarray(p, dtype=np.float64)))


def _decimate(p: np.ndarray, spacing: float) -> np.ndarray:
    """Keep points at least ``spacing`` apart along the polyline; both ends kept."""
    return p[decimate_indices(np.ascontiguousarray(p), float(spacing))]


def _run_traces(fld: Field, crit: CriticalPoints, params: TraceParams):
    """Trace the core and level-2 streamlines.

    Returns
    -------
    traces : list of ``(start_key, points, end_kind, end_ref, end_index)``
        One per polyline id; ``start_key`` is ``("c", k)`` for a critical point or
        ``("s", pid)`` for a seed.
    cpos : (K', 3) float64
        Critical positions, the found ones first, then the sinks where traces stalled
        (cells the corner-sign test missed); those end as ``END_CRITICAL`` on them.
    """
    inside = fld.inside
    shape = inside.shape
    owner = np.full(shape, -1, dtype=np.int32)
    owner_index = np.zeros(shape, dtype=np.int32)
    crit_grid = np.full(shape, -1, dtype=np.int32)
    cpos = np.ascontiguousarray(crit.positions, dtype=np.float64).reshape(-1, 3)
    hi = np.array(shape[::-1]) - 1
    for k in range(len(crit)):
        ix, iy, iz = np.clip(np.floor(cpos[k] + 0.5).astype(int), 0, hi)
        if crit_grid[iz, iy, ix] < 0:
            crit_grid[iz, iy, ix] = k
    traces = []

    def run(start, start_crit, key, free_radius, prefix=None):
        nonlocal cpos
        pid = len(traces)
        pts, kind, ref, index = trace(
            fld.vectors, inside, owner, owner_index, crit_grid, cpos,
            float(start[0]), float(start[1]), float(start[2]), start_crit, pid,
            params.step_min, params.step_max, params.crit_radius, free_radius,
            params.max_steps,
        )  # fmt: skip
        if kind == END_EXIT and len(pts) > 1:
            pts = pts[:-1]  # the last step left the object: keep the skeleton inside
        if kind == END_STALL:
            # later traces into the same basin must end here, not stall beside it
            ref, kind = len(cpos), END_CRITICAL
            cpos = np.vstack([cpos, pts[-1][None]])
            ix, iy, iz = np.clip(np.floor(pts[-1] + 0.5).astype(int), 0, hi)
            if crit_grid[iz, iy, ix] < 0:
                crit_grid[iz, iy, ix] = ref
        if prefix is not None:  # the saddle itself heads its exits
            pts = np.vstack([prefix[None], pts])
        traces.append((key, pts, int(kind), int(ref), int(index)))
        mark(owner, owner_index, pts, pid)
        return pts

    # the core skeleton: out of every saddle along its unstable directions (section 3)
    for k in crit.of_kind(SADDLE):
        for d in crit.outgoing_directions(int(k)):
            start = cpos[k] + params.crit_radius * d
            run(start, int(k), ("c", int(k)), params.crit_radius + 1.0, prefix=cpos[k].copy())
    # attracting points with no saddle still belong to the skeleton (a blob's centre)
    for k in crit.of_kind(ATTRACTING):
        ix, iy, iz = np.clip(np.floor(cpos[k] + 0.5).astype(int), 0, hi)
        if owner[iz, iy, ix] < 0:
            traces.append((("c", int(k)), cpos[k][None].copy(), -1, -1, -1))
            mark(owner, owner_index, cpos[k][None], len(traces) - 1)
    # level 2: seeds farthest from the skeleton first, so limb tips go before mid-limb
    seeds = level2_seeds(fld, params)
    if len(seeds):
        skel = np.concatenate([t[1] for t in traces], axis=0) if traces else np.zeros((0, 3))
        dmin = _min_dist(seeds, skel)
        done = np.zeros(len(seeds), dtype=bool)
        while True:
            cand = np.where(done | (dmin < params.seed_skip), -np.inf, dmin)
            s = int(np.argmax(cand))
            if cand[s] == -np.inf:  # (+inf: no skeleton yet, the first seed starts it)
                break
            done[s] = True
            pts = run(seeds[s], -1, ("s", len(traces)), 0.0)
            dmin = np.minimum(dmin, _min_dist(seeds, pts))
    return traces, cpos


def _min_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each of ``a`` (S, 3) to the nearest of ``b`` (M, 3); inf if M == 0."""
    if len(b) == 0:
        return np.full(len(a), np.inf)
    # compiled: the numpy form built an (S, chunk, 3) temporary per call, a fifth of the
    # tracing time; the sums are the same ((dx^2 + dy^2) + dz^2, sqrt of the least)
    return nearest_distance(
        np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
    )


def _build_graph(traces, cpos: np.ndarray) -> _Graph:
    """Nodes at starts, critical ends, junctions and free ends; edges between them."""
    keys: dict[tuple, int] = {}
    pos: list[np.ndarray] = []

    def node(key, p):
        if key not in keys:
            keys[key] = len(pos)
            pos.append(np.asarray(p, dtype=np.float64))
        return keys[key]

    # hits on each polyline split it; the hitting trace ends on the split point
    cuts: dict[int, set[int]] = {pid: set() for pid in range(len(traces))}
    for _, _, kind, ref, index in traces:
        if kind == END_SKELETON:
            cuts[ref].add(index)

    def point_key(pid: int, index: int):
        """Node key of point ``index`` of polyline ``pid`` (its start, end or a junction)."""
        start, pts, kind, ref, _ = traces[pid]
        if index <= 0:
            return start, pts[0]
        if index >= len(pts) - 1:
            return end_key(pid)
        return ("j", pid, index), pts[index]

    def end_key(pid: int):
        _, pts, kind, ref, index = traces[pid]
        if kind == END_CRITICAL:
            return ("c", ref), cpos[ref]
        if kind == END_SKELETON:
            return point_key(ref, index)
        if len(pts) == 1:
            return traces[pid][0], pts[0]
        return ("e", pid, kind), pts[-1]

    edges: dict[int, tuple[int, int, np.ndarray]] = {}
    for pid, (start, pts, kind, ref, index) in enumerate(traces):
        if kind == END_SKELETON:
            pts = np.vstack([pts, traces[ref][1][index][None]])
        a = node(start, pts[0])
        if len(pts) == 1:
            continue
        bounds = [0] + sorted(i for i in cuts[pid] if 0 < i < len(pts) - 1) + [len(pts) - 1]
        prev = a
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            if hi == len(pts) - 1:
                key, p = end_key(pid) if kind != END_SKELETON else point_key(ref, index)
            else:
                key, p = point_key(pid, hi)
            b = node(key, p)
            seg = pts[lo : hi + 1]
            if len(seg) >= 2 and not (prev == b and _polyline_length(seg) < 2.0):
                edges[len(edges)] = (prev, b, seg)
            prev = b
    exits = {n for k, n in keys.items() if k[0] == "e" and k[2] == END_EXIT}
    return _Graph(pos=pos, edges=edges, exits=exits)


def _prune_and_merge(
    g: _Graph,
    charges: np.ndarray,
    prune_length: float,
    prune_factor: float,
    exit_prune_length: float = 0.0,
    twin_distance: float = 2.0,
) -> None:
    """Drop spurs, then merge chains through degree-2 nodes, until nothing changes.

    A leaf edge is a spur when it is shorter than ``prune_length`` or its free end lies
    inside ``prune_factor`` x the inscribed ball at its other end (the radius is the
    distance to the nearest charge less half a voxel).  The last edge of a graph is
    judged from its wider end, and a blob is left as a single node.  Of two leaves
    ending within ``twin_distance`` of each other the shorter goes.
    """
    radius: dict[int, float] = {}

    def ball(n: int) -> float:
        if n not in radius:
            radius[n] = float(_radii(g.pos[n][None, :], charges)[0])
        return radius[n]

    changed = True
    while changed:
        changed = False
        deg = g.degree()
        for e, (a, b, pts) in sorted(g.edges.items()):
            if a == b or (deg[a] != 1 and deg[b] != 1):
                continue
            if deg[a] == 1 and deg[b] == 1:
                if _covered_by_one_ball(pts, charges, prune_factor):
                    # a blob (sphere): the skeleton is the most interior point
                    g.pos.append(pts[int(np.argmax(_radii(pts, charges)))])
                    del g.edges[e]
                    changed = True
                    continue
                hub, leaf = (a, b) if ball(a) >= ball(b) else (b, a)
            else:
                hub, leaf = (b, a) if deg[a] == 1 else (a, b)
                if deg[hub] < 3:
                    continue
            length = _polyline_length(pts)
            short = length < prune_length and deg[hub] >= 3
            # a streamline that ran out through the surface found no sink: on noisy
            # hulls these are phantom-volume spurs, kept only when long
            short |= leaf in g.exits and length < exit_prune_length and deg[hub] >= 3
            inside_ball = np.linalg.norm(g.pos[leaf] - g.pos[hub]) <= prune_factor * ball(hub)
            if short or inside_ball:
                del g.edges[e]
                deg[a] -= 1
                deg[b] -= 1
                changed = True
        changed |= _drop_twin_leaves(g, twin_distance)
        changed |= _merge_degree2(g)


def _drop_twin_leaves(g: _Graph, distance: float) -> bool:
    """Of two leaf edges whose free ends are within ``distance``, drop the shorter.

    Two streamlines that end side by side (noisy hulls) mark one extremity, not two.
    """
    deg = g.degree()
    leaves = []  # (edge, free end node, length)
    for e, (a, b, pts) in sorted(g.edges.items()):
        if a != b and (deg[a] == 1) != (deg[b] == 1):
            leaves.append((e, a if deg[a] == 1 else b, _polyline_length(pts)))
    dropped = False
    gone: set[int] = set()
    for i, (e1, n1, l1) in enumerate(leaves):
        for e2, n2, l2 in leaves[i + 1 :]:
            if e1 in gone or e2 in gone:
                continue
            if np.linalg.norm(g.pos[n1] - g.pos[n2]) < distance:
                e = e1 if (l1, e1) < (l2, e2) else e2
                del g.edges[e]
                gone.add(e)
                dropped = True
    return dropped


def _components(g: _Graph) -> list[list[int]]:
    """Node lists of the connected components that have edges, largest first."""
    parent = {n: n for a, b, _ in g.edges.values() for n in (a, b)}

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b, _ in g.edges.values():
        parent[root(a)] = root(b)
    comps: dict[int, list[int]] = {}
    for n in sorted(parent):
        comps.setdefault(root(n), []).append(n)
    return sorted(comps.values(), key=lambda c: (-len(c), c[0]))


def _split_edge(g: _Graph, e: int, i: int) -> int:
    """Node at point ``i`` of edge ``e`` (splitting the edge when ``i`` is inside it)."""
    a, b, pts = g.edges[e]
    if i <= 0:
        return a
    if i >= len(pts) - 1:
        return b
    g.pos.append(pts[i].copy())
    n = len(g.pos) - 1
    g.edges[e] = (a, n, pts[: i + 1])
    g.edges[max(g.edges) + 1] = (n, b, pts[i:])
    return n


def _bridge_components(g: _Graph, inside: np.ndarray) -> None:
    """Join components by the shortest inside voxel path until one is left.

    Streamlines can miss each other (a saddle the cell test missed, a trace that left
    the object); the bridge is the shortest way through the volume, so the result
    stays inside and the graph connected.
    """
    shape = inside.shape
    hi = np.array(shape[::-1]) - 1
    while True:
        comps = _components(g)
        if len(comps) < 2:
            return
        comp_of = {n: k for k, c in enumerate(comps) for n in c}
        items = sorted(g.edges.items())
        pts = np.concatenate([p for _, (_, _, p) in items])
        edge_id = np.concatenate([np.full(len(p), e) for e, (_, _, p) in items])
        point_id = np.concatenate([np.arange(len(p)) for _, (_, _, p) in items])
        comp = np.concatenate([np.full(len(p), comp_of[a]) for _, (a, _, p) in items])
        vox = np.clip(np.floor(pts + 0.5).astype(np.int64), 0, hi)
        flat = np.ravel_multi_index((vox[:, 2], vox[:, 1], vox[:, 0]), shape)
        ok = inside.ravel()[flat]
        flat, first = np.unique(flat[ok], return_index=True)  # the first claim wins
        owner = np.flatnonzero(ok)[first]
        label = np.full(inside.size, -1, dtype=np.int32)
        label[flat] = comp[owner]
        path = bridge_path(inside, label.reshape(shape))
        if len(path) == 0:
            return  # no inside path (cannot happen for one connected volume)
        lookup = dict(zip(flat.tolist(), owner.tolist(), strict=True))
        k0 = lookup[int(np.ravel_multi_index(tuple(path[0]), shape))]
        k1 = lookup[int(np.ravel_multi_index(tuple(path[-1]), shape))]
        e0, i0 = int(edge_id[k0]), int(point_id[k0])
        e1, i1 = int(edge_id[k1]), int(point_id[k1])
        n1 = _split_edge(g, e1, i1)
        n0 = _split_edge(g, e0, i0) if e0 != e1 else n1
        line = np.vstack([g.pos[n0][None], path[1:-1, ::-1].astype(np.float64), g.pos[n1][None]])
        g.edges[max(g.edges) + 1] = (n0, n1, line)


def _radii(pts: np.ndarray, charges: np.ndarray) -> np.ndarray:
    """Inscribed-ball radius (voxels) at each point: nearest charge less half a voxel."""
    if len(charges) == 0:
        return np.zeros(len(pts))
    return nearest_distance(np.ascontiguousarray(pts, dtype=np.float64), charges) - 0.5


def _covered_by_one_ball(pts: np.ndarray, charges: np.ndarray, factor: float) -> bool:
    """Whether both ends of a polyline lie in the widest inscribed ball along it."""
    sub = pts[:: max(1, len(pts) // 32)]
    r = _radii(sub, charges)
    m = int(np.argmax(r))
    reach = factor * r[m]
    return bool(
        np.linalg.norm(pts[0] - sub[m]) <= reach and np.linalg.norm(pts[-1] - sub[m]) <= reach
    )


def _merge_degree2(g: _Graph) -> bool:
    """Join the two edges at every degree-2 node (not self-loops); True if any joined."""
    merged = False
    inc = g.incident()
    for n in range(len(g.pos)):
        es = inc[n]
        if len(es) != 2 or es[0] not in g.edges or es[1] not in g.edges:
            continue
        (a1, b1, p1), (a2, b2, p2) = g.edges[es[0]], g.edges[es[1]]
        if a1 == b1 or a2 == b2:
            continue
        p1 = p1 if b1 == n else p1[::-1]  # orient: ... -> n
        p2 = p2 if a2 == n else p2[::-1]  # orient: n -> ...
        u = a1 if b1 == n else b1
        v = b2 if a2 == n else a2
        del g.edges[es[0]], g.edges[es[1]]
        e = min(es)
        g.edges[e] = (u, v, np.vstack([p1, p2[1:]]))
        for m in (u, v):
            inc[m] = [e if x in es else x for x in inc[m]]
            inc[m] = list(dict.fromkeys(inc[m]))
        inc[n] = []
        merged = True
    return merged


def trace_skeleton(
    fld: Field,
    crit: CriticalPoints,
    origin: np.ndarray,
    voxel_size: float,
    params: TraceParams | None = None,
) -> CurveSkeleton:
    """Core and level-2 streamlines, as a pruned graph in world coordinates.

    Parameters
    ----------
    fld : Field
        From :func:`hullskel.worker.curve.field.repulsive_field`.
    crit : CriticalPoints
        From :func:`hullskel.worker.curve.critical.critical_points` on ``fld``.
    origin : (3,) float
        World ``(x, y, z)`` of voxel [0, 0, 0]'s centre.
    voxel_size : float
        World units per voxel.
    params : TraceParams, optional

    Returns
    -------
    CurveSkeleton
    """
    params = params or TraceParams()
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    traces, cpos = _run_traces(fld, crit, params)
    g = _build_graph(traces, cpos)
    charges = fld.charges.astype(np.float64)
    prune = (params.prune_length, params.prune_factor, params.exit_prune_length)
    _prune_and_merge(g, charges, *prune)
    if len(_components(g)) > 1:
        _bridge_components(g, fld.inside)
        _prune_and_merge(g, charges, *prune)
    used = sorted({n for a, b, _ in g.edges.values() for n in (a, b)})
    if not used and g.pos:
        # a blob: the skeleton is its most interior node
        used = [int(np.argmax(_radii(np.array(g.pos), charges)))]
    if not g.pos and fld.inside.any():
        # too thin for any cell or seed (a wire): its most interior voxel stands for it
        vox = np.argwhere(fld.inside)[:, ::-1].astype(np.float64)
        g.pos.append(vox[int(np.argmax(_radii(vox, charges)))])
        used = [0]
    remap = {n: i for i, n in enumerate(used)}
    nodes_v = np.array([g.pos[n] for n in used], dtype=np.float64).reshape(-1, 3)
    items = sorted(g.edges.items())
    edges = np.array([(remap[a], remap[b]) for _, (a, b, _) in items], dtype=np.int64)
    lines_v = [_decimate(p, params.spacing) for _, (_, _, p) in items]
    return CurveSkeleton(
        nodes=origin + voxel_size * nodes_v,
        edges=edges.reshape(-1, 2),
        polylines=[origin + voxel_size * p for p in lines_v],
        nodes_voxel=nodes_v,
        polylines_voxel=lines_v,
        critical=crit,
        origin=origin,
        voxel_size=float(voxel_size),
    )


def curve_skeleton(
    occupancy: np.ndarray,
    origin: np.ndarray,
    voxel_size: float,
    force_order: int = 3,
    seed_percent: float = 40.0,
    max_seeds: int | None = None,
    method: str = "auto",
    params: TraceParams | None = None,
) -> CurveSkeleton:
    """Curve skeleton of a voxel volume by the repulsive force field (sections 2-4).

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
        The volume, indexed ``[z, y, x]``.
    origin : (3,) float
        World ``(x, y, z)`` of voxel [0, 0, 0]'s centre.
    voxel_size : float
        World units (rig units, mm by default) per voxel.
    force_order : int, default 3
        ``n`` of the field (eq. 1).
    seed_percent : float, default 40
        Share (%) of divergence minima used as level-2 seeds.
    max_seeds : int, optional
        Cap on level-2 seeds.
    method : {"auto", "fft", "direct", "split"}
        Field computation.
    params : TraceParams, optional
        Other streamline settings; ``seed_percent`` and ``max_seeds`` override its fields.

    Returns
    -------
    CurveSkeleton
    """
    if not voxel_size > 0:
        raise ValueError(f"voxel_size must be positive, got {voxel_size}")
    params = replace(params or TraceParams(), seed_percent=seed_percent, max_seeds=max_seeds)
    t0 = time.perf_counter()
    fld = repulsive_field(occupancy, force_order=force_order, method=method)
    t1 = time.perf_counter()
    crit = critical_points(fld.vectors, fld.inside)
    t2 = time.perf_counter()
    skel = trace_skeleton(fld, crit, origin, voxel_size, params)
    t3 = time.perf_counter()
    skel.timings_s = {"field": t1 - t0, "critical": t2 - t1, "streamlines": t3 - t2}
    return skel
