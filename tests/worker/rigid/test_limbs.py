"""Segmentation (section 5.2.3): resampling, legs/spine/arms on an ideal skeleton."""

from __future__ import annotations

import numpy as np
import pytest
from hullskel.worker.rigid.limbs import (
    MAX_TORTUOSITY,
    _Linker,
    arc_length,
    cut_at_junction,
    geodesic_from,
    resample_polylines,
    segment_skeleton,
    skeleton_tips,
)
from hullskel.worker.rigid.linking import neighbours
from hullskel.worker.synthetic.body import posed_body
from test_rigid import bone_polylines


def test_resample_spacing_and_dedup():
    line = np.column_stack([np.zeros(5), np.zeros(5), np.linspace(0, 10, 5)])
    pts = resample_polylines([line, line.copy(), np.full((2, 3), np.nan)], 1.0)
    assert len(pts) == 11  # duplicates merged, NaN dropped
    assert np.allclose(np.diff(np.sort(pts[:, 2])), 1.0)
    assert resample_polylines([], 1.0).shape == (0, 3)


def test_segments_of_an_ideal_skeleton():
    body = posed_body("a_pose")
    j = body.joints
    pts = resample_polylines(bone_polylines(j), 15.0)
    torso = int(np.argmin(np.linalg.norm(pts - j["torso"], axis=1)))
    seg = segment_skeleton(pts, torso, np.array([0, 0, 1.0]), 1750.0, 15.0)
    assert seg.spine is not None and len(seg.legs) == 2 and len(seg.arms) == 2
    assert not seg.warnings
    assert np.linalg.norm(seg.spine.path[-1] - j["head"]) < 30
    feet = sorted(
        np.linalg.norm(leg.path[-1] - j[a])
        for leg in seg.legs
        for a in ("left_ankle", "right_ankle")
    )
    assert feet[0] < 30 and feet[1] < 30
    hands = [
        min(np.linalg.norm(arm.path[-1] - j[w]) for w in ("left_wrist", "right_wrist"))
        for arm in seg.arms
    ]
    assert max(hands) < 30
    for limb in [seg.spine, *seg.legs]:
        assert limb.indices[0] == torso
    for limb in seg.arms:  # rooted on the spine
        assert limb.indices[0] in seg.spine.indices
    for limb in [seg.spine, *seg.legs, *seg.arms]:
        assert np.all(np.diff(arc_length(limb.path)) <= 0.10 * 1750.0 + 1e-6)  # link radius


def test_cut_at_junction():
    trunk = np.column_stack([np.zeros(20), np.zeros(20), np.arange(20.0)])
    arm_path = np.concatenate([trunk[:15], [[k, 0, 14.0] for k in range(1, 10)]])

    class A:
        path = arm_path

    part, j = cut_at_junction(A, trunk, 1.5)
    assert j == 15 and np.allclose(part[0], [1, 0, 14])


def test_a_wandering_link_gives_way_to_the_geodesic():
    """Two routes from the start to the goal: a straight one with a small gap (the DFS
    cannot see across it with tight thresholds) and a long smooth loop. The linked path
    may take the loop; the length check then swaps in the shortest route."""
    spacing = 1.0
    straight = np.column_stack([np.zeros(41), np.zeros(41), np.linspace(0, 40, 41)])
    straight = np.delete(straight, [19, 20], axis=0)  # a 3-spacing gap
    t = np.linspace(0, np.pi, 200)
    loop = np.column_stack([30 * np.sin(t), np.zeros_like(t), 20 - 20 * np.cos(t)])
    pts = np.concatenate([straight, loop[1:-1]])
    start, goal = 0, len(straight) - 1  # (0, 0, 0) -> (0, 0, 40)
    link = _Linker(pts, neighbours(pts, 8.0), goal, spacing)
    geo = link.geodesic(start, None)
    assert geo[0] == start and geo[-1] == goal
    assert arc_length(pts[geo])[-1] < 42.0
    res = link(start)
    assert res.ok
    assert arc_length(pts[res.path])[-1] <= MAX_TORTUOSITY * 40.0 + 4.0 * spacing


def test_second_leg_reaches_a_torso_point_high_on_the_trunk():
    """A short-legged figure (CesiumMan's proportions: hips at 0.41 H, the legs'
    skeletons meeting 0.08 H above them) whose first torso point sits at the chest, where
    its centre of gravity is: the old rule blocked a limb's radius around the lower 70 %
    of the first leg's path, the junction included, so the second foot could not link
    and a hand hanging below that torso point became the second leg."""
    H = 1521.0
    P = {
        k: np.array(v, float)
        for k, v in {
            "head": (0, 0, 1384), "neck": (0, 0, 1080), "junction": (0, 0, 743),
            "l_hip": (-67, 0, 619), "l_knee": (-77, 10, 358), "l_ankle": (-75, 0, 91),
            "l_toe": (-100, 120, 28), "r_hip": (67, 0, 619), "r_knee": (77, 10, 358),
            "r_ankle": (75, 0, 91), "r_toe": (100, 120, 28), "l_sh": (-90, 0, 1030),
            "l_el": (-300, 0, 968), "l_wr": (-450, 0, 888), "l_hand": (-540, 0, 800),
            "r_sh": (90, 0, 1030), "r_el": (300, 0, 968), "r_wr": (450, 0, 888),
            "r_hand": (540, 0, 800),
        }.items()
    }  # fmt: skip
    chains = [
        ("head", "neck", "junction"),
        ("junction", "l_hip", "l_knee", "l_ankle", "l_toe"),
        ("junction", "r_hip", "r_knee", "r_ankle", "r_toe"),
        ("neck", "l_sh", "l_el", "l_wr", "l_hand"),
        ("neck", "r_sh", "r_el", "r_wr", "r_hand"),
    ]
    lines = [
        P[a] + np.linspace(0, 1, 20)[:, None] * (P[b] - P[a])
        for ch in chains
        for a, b in zip(ch[:-1], ch[1:], strict=True)
    ]
    pts = resample_polylines(lines, 15.0)
    chest = int(np.argmin(np.linalg.norm(pts - [0, 0, 1047.0], axis=1)))
    seg = segment_skeleton(pts, chest, np.array([0, 0, 1.0]), H, 15.0)
    assert len(seg.legs) == 2 and len(seg.arms) == 2, seg.warnings
    ends = sorted(
        min(np.linalg.norm(leg.path[-1] - P[t]) for leg in seg.legs) for t in ("l_toe", "r_toe")
    )
    assert ends[1] < 20, ends  # each foot ends a leg
    for arm in seg.arms:
        assert min(np.linalg.norm(arm.path[-1] - P[h]) for h in ("l_hand", "r_hand")) < 20


def test_a_hand_raised_above_the_head_is_not_the_spines_end():
    """The spine is linked from the highest point, which a raised hand can be; a thin tip
    (little volume around it) gives way to the highest thick tip above the torso, the head."""
    j = dict(posed_body("a_pose").joints)
    j["right_elbow"] = j["right_shoulder"] + [0.0, 0.0, 300.0]
    j["right_wrist"] = j["right_elbow"] + [0.0, 0.0, 260.0]
    assert j["right_wrist"][2] > j["head"][2] + 200
    pts = resample_polylines(bone_polylines(j), 15.0)
    torso = int(np.argmin(np.linalg.norm(pts - j["torso"], axis=1)))
    up = np.array([0, 0, 1.0])
    near_head = np.linalg.norm(pts - j["head"], axis=1) < 120
    on_trunk = np.linalg.norm(pts[:, :2] - j["torso"][:2], axis=1) < 60
    density = np.where(near_head | on_trunk, 0.9, 0.2)  # head and trunk thick, limbs thin
    plain = segment_skeleton(pts, torso, up, 1750.0, 15.0)
    assert np.linalg.norm(plain.spine.path[-1] - j["right_wrist"]) < 30  # the premise
    seg = segment_skeleton(pts, torso, up, 1750.0, 15.0, density)
    assert np.linalg.norm(seg.spine.path[-1] - j["head"]) < 30
    hands = [
        min(np.linalg.norm(arm.path[-1] - j[w]) for w in ("left_wrist", "right_wrist"))
        for arm in seg.arms
    ]
    assert len(hands) == 2 and max(hands) < 30


def test_tips_and_geodesics_do_not_depend_on_up():
    """The extremities are the points farthest along the skeleton from the trunk in their
    neighbourhood: the head, both wrists and both ankles, whichever way the body lies; the
    arc length from the head to an ankle runs down the spine and the leg."""
    j = posed_body("a_pose").joints
    pts = resample_polylines(bone_polylines(j), 15.0)
    nbrs = neighbours(pts, 120.0)
    root = int(np.argmin(np.linalg.norm(pts - j["torso"], axis=1)))
    arc, pred = geodesic_from(pts, nbrs, 15.0, root)
    assert arc[root] == 0.0 and pred[root] == -1
    tips = skeleton_tips(pts, arc, 45.0, 90.0)
    ends = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
    assert len(tips) == 5
    for name in ends:
        assert min(np.linalg.norm(pts[tips] - j[name], axis=1)) < 20, name
    head = int(np.argmin(np.linalg.norm(pts - j["head"], axis=1)))
    ankle = int(np.argmin(np.linalg.norm(pts - j["left_ankle"], axis=1)))
    arc_h, _ = geodesic_from(pts, nbrs, 15.0, head)
    chain = sum(
        np.linalg.norm(j[b] - j[a])
        for a, b in [
            ("head", "neck"),
            ("neck", "torso"),
            ("torso", "left_hip"),
            ("left_hip", "left_knee"),
            ("left_knee", "left_ankle"),
        ]
    )
    assert arc_h[ankle] == pytest.approx(chain, rel=0.03)


def test_given_starts_override_the_lowest_and_highest_points():
    """A rig whose up (+x) lies across the body (the body lies on its side): with the head
    and the feet named, the spine and legs are linked from them, not from the lowest and
    highest points along that up (one arm's hand and the other's)."""
    j = posed_body("a_pose").joints
    pts = resample_polylines(bone_polylines(j), 15.0)
    torso = int(np.argmin(np.linalg.norm(pts - j["torso"], axis=1)))
    idx = {n: int(np.argmin(np.linalg.norm(pts - j[n], axis=1))) for n in j}
    side_up = np.array([1.0, 0, 0])  # the rig's up across the body: lowest points are one side's
    plain = segment_skeleton(pts, torso, side_up, 1750.0, 15.0)
    assert plain.spine is None or np.linalg.norm(plain.spine.path[-1] - j["head"]) > 200
    seg = segment_skeleton(
        pts,
        torso,
        side_up,
        1750.0,
        15.0,
        starts={"legs": [idx["left_ankle"], idx["right_ankle"]], "spine": [idx["head"]]},
    )
    assert np.linalg.norm(seg.spine.path[-1] - j["head"]) < 20
    ends = sorted(
        min(np.linalg.norm(leg.path[-1] - j[a]) for leg in seg.legs)
        for a in ("left_ankle", "right_ankle")
    )
    assert ends[1] < 20


def test_radius_components_match_naive():
    from hullskel.worker.rigid.limbs import radius_components
    from naive_rigid import components
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(31)
    clouds = [rng.uniform(0, s, (n, 3)) for n, s in [(1, 1.0), (2, 1.0), (60, 10.0), (200, 8.0)]]
    clouds.append(np.repeat(rng.uniform(0, 5, (10, 3)), 3, axis=0))  # duplicates
    for pts in clouds:
        for r in (0.5, 1.5, 3.0):
            fast = radius_components(pts, r)
            pairs = cKDTree(pts).query_pairs(r, output_type="ndarray")
            assert np.array_equal(fast, components(len(pts), pairs))
            g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts),) * 2)
            assert np.array_equal(fast, connected_components(g, directed=False)[1])
    assert radius_components(np.zeros((0, 3)), 1.0).shape == (0,)


def test_near_matches_naive():
    from hullskel.worker.rigid.limbs import _near
    from naive_rigid import near

    rng = np.random.default_rng(32)
    for _ in range(20):
        pts = rng.uniform(0, 20, (150, 3))
        path = rng.uniform(5, 15, (int(rng.integers(1, 40)), 3))
        r = float(rng.uniform(0.5, 6.0))
        assert np.array_equal(_near(pts, path, r), near(pts, path, r))
    # points exactly at the radius (grid distances) are not within it
    grid = np.stack(np.meshgrid(*[np.arange(5.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    assert np.array_equal(_near(grid, grid[:1], 2.0), near(grid, grid[:1], 2.0))
    assert not _near(grid, np.zeros((0, 3)), 2.0).any()


def test_hop_graph_is_the_coo_route_matrix():
    from hullskel.worker.rigid.limbs import _HopGraph
    from naive_rigid import hop_csr
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(33)
    for n, k in [(80, 64), (200, 8), (5, 64)]:
        pts = rng.uniform(0, 10, (n, 3))
        pts[-1] = pts[0]  # a duplicate point
        nbrs = neighbours(pts, 4.0, k=k)
        graph = _HopGraph.of(nbrs, 1.5)
        ref = hop_csr(nbrs, 1.5)
        for blocked in (None, rng.random(n) < 0.2):
            g = graph.csr(blocked)
            want = ref
            if blocked is not None:
                coo = ref.tocoo()
                keep = ~(blocked[coo.row] | blocked[coo.col])
                want = type(ref)(
                    (coo.data[keep], (coo.row[keep], coo.col[keep])), shape=ref.shape
                ).tocsr()
                want.sort_indices()
            assert np.array_equal(g.indptr, want.indptr)
            assert np.array_equal(g.indices, want.indices)
            assert np.array_equal(g.data, want.data)
            a = dijkstra(g, directed=False, indices=0, return_predecessors=True)
            b = dijkstra(want, directed=False, indices=0, return_predecessors=True)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_resample_merge_matches_naive():
    from naive_rigid import unique_cells

    rng = np.random.default_rng(34)
    for scale in (3.0, 40.0, 1e4):
        pts = rng.uniform(-scale, scale, (300, 3))
        pts = np.concatenate([pts, pts[:50] + 1e-3])  # near-duplicates in the same cells
        # one-point polylines are kept as they are, so the merge alone is compared
        out = resample_polylines([p[None] for p in pts], 1.0)
        assert np.array_equal(out, unique_cells(pts, 1.0))


def test_geodesic_arc_and_tips_match_naive():
    from naive_rigid import arc_from_predecessors, tips

    rng = np.random.default_rng(35)
    for seed in range(4):
        # a few random branches from a trunk, plus a detached blob (unreachable)
        trunk = np.column_stack([np.zeros(30), np.zeros(30), np.arange(30.0)])
        parts = [trunk]
        for _ in range(3):
            base = trunk[rng.integers(5, 25)]
            d = rng.normal(size=3)
            parts.append(base + np.arange(1, 15)[:, None] * d / np.linalg.norm(d))
        parts.append(rng.uniform(100, 103, (6, 3)))
        pts = np.concatenate(parts) + rng.normal(0, 0.05, (sum(len(p) for p in parts), 3))
        nbrs = neighbours(pts, 3.0)
        arc, pred = geodesic_from(pts, nbrs, 1.0, seed)
        assert np.array_equal(arc, arc_from_predecessors(pts, pred, seed))
        assert np.isinf(arc[-6:]).all()
        for radius, apart in [(3.0, 6.0), (1.5, 2.0), (6.0, 0.5)]:
            assert np.array_equal(
                skeleton_tips(pts, arc, radius, apart), tips(pts, arc, radius, apart)
            )
    assert len(skeleton_tips(pts, np.full(len(pts), np.inf), 3.0, 6.0)) == 0
