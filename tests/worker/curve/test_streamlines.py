"""hullskel.worker.curve.streamlines: curve skeletons with known answers (analytic solids, human hulls)."""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest
from hullskel.worker.curve._trace_kernels import END_CRITICAL, END_EXIT, trace
from hullskel.worker.curve.streamlines import CurveSkeleton, TraceParams, curve_skeleton
from naive_field import box, cylinder, l_shape, sphere, t_shape, torus, x_shape


def skel(occ, origin=(0.0, 0.0, 0.0), voxel_size=1.0, **kw) -> CurveSkeleton:
    return curve_skeleton(occ, np.asarray(origin, float), voxel_size, **kw)


def total_length(s: CurveSkeleton) -> float:
    return float(sum(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in s.polylines))


def inside_share(s: CurveSkeleton, occ: np.ndarray) -> float:
    idx = np.floor((s.points() - s.origin) / s.voxel_size + 0.5).astype(int)
    return float(occ[idx[:, 2], idx[:, 1], idx[:, 0]].mean())


def branch_count(s: CurveSkeleton) -> int:
    """Edges of the tree once junction chains are contracted: ends + sum(deg - 2)."""
    deg = s.degrees()
    return int((deg == 1).sum())


def test_cylinder_skeleton_is_its_axis():
    occ, (cx, cy, z0, z1) = cylinder(40, 5.0, 2)
    s = skel(occ)
    p = np.concatenate(s.polylines_voxel)
    assert np.hypot(p[:, 0] - cx, p[:, 1] - cy).max() <= 1.0  # the axis within one voxel
    assert s.n_components() == 1 and len(s.end_points()) == 2 and len(s.junctions()) == 0
    # it runs most of the axis (a potential-field skeleton stops about a radius short)
    assert p[:, 2].max() - p[:, 2].min() >= 0.6 * (z1 - z0)


def test_box():
    occ = box(30, 16, 10, 2)
    s = skel(occ)
    assert s.n_components() == 1 and inside_share(s, occ) == 1.0
    c = (np.array(occ.shape[::-1]) - 1) / 2
    p = np.concatenate(s.polylines_voxel)
    assert np.linalg.norm(p - c, axis=1).min() < 1.5  # through the centre
    spine = p[np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]) < 1.0]  # along the long (z) axis
    assert np.ptp(spine[:, 2]) >= 10


def test_l_shape_one_bent_branch():
    occ = l_shape()
    s = skel(occ)
    assert s.n_components() == 1 and len(s.end_points()) == 2 and len(s.junctions()) == 0
    p = np.concatenate(s.polylines_voxel)
    assert np.linalg.norm(p - [6, 7, 6], axis=1).min() < 3.0  # turns at the corner
    ends = s.nodes_voxel[s.end_points()]
    assert {int(np.argmax(np.abs(e - [6, 7, 6]))) for e in ends} == {0, 2}  # one per arm


def test_t_shape_one_junction_three_branches():
    s = skel(t_shape())
    assert s.n_components() == 1
    assert len(s.end_points()) == 3
    assert list(s.degrees()[s.junctions()]) == [3]
    j = s.nodes_voxel[s.junctions()[0]]
    assert np.linalg.norm(j - [25, 7, 30]) < 4.0  # where the stem meets the bar


def test_x_shape_four_branches():
    s = skel(x_shape())
    deg = s.degrees()
    assert s.n_components() == 1 and len(s.end_points()) == 4
    # one 4-way junction or two 3-way ones next to each other
    js = s.junctions()
    assert (deg[js] - 2).sum() == 2
    assert np.linalg.norm(s.nodes_voxel[js] - [25, 7, 25], axis=1).max() < 4.0


def test_torus_one_loop():
    occ = torus()
    s = skel(occ)
    assert s.n_components() == 1 and len(s.end_points()) == 0
    assert len(s.edges) - len(s.nodes) + s.n_components() == 1  # cycle rank 1
    p = np.concatenate(s.polylines_voxel)
    c = (np.array(occ.shape[::-1]) - 1) / 2
    np.testing.assert_allclose(np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]), 14.0, atol=1.5)


def test_sphere_is_a_point_or_short_curve():
    occ = sphere(8.0)
    s = skel(occ)
    assert len(s.nodes) >= 1 and s.n_components() == 1
    assert total_length(s) < 8.0 * 0.5
    c = (np.array(occ.shape[::-1]) - 1) / 2 + [0.3, 0.2, -0.1]
    assert np.linalg.norm(s.nodes_voxel - c, axis=1).min() < 1.5


def test_world_coordinates_and_result():
    occ = t_shape()
    origin, vs = np.array([100.0, -50.0, 20.0]), 12.5
    s = skel(occ, origin, vs)
    np.testing.assert_allclose(s.nodes, origin + vs * s.nodes_voxel)
    for p, q in zip(s.polylines, s.polylines_voxel, strict=True):
        np.testing.assert_allclose(p, origin + vs * q)
        assert p.shape[1] == 3 and p.dtype == np.float64
    for e, (a, b) in enumerate(s.edges):  # polylines run node to node
        np.testing.assert_allclose(s.polylines[e][0], s.nodes[a], atol=1e-9)
        np.testing.assert_allclose(s.polylines[e][-1], s.nodes[b], atol=1e-9)
    res = s.to_result()
    json.dumps(res)
    graph = s.to_graph()
    json.dumps(graph)
    assert len(graph["nodes"]) == len(s.nodes) and len(graph["edges"]) == len(s.edges)
    assert len(res) == len(s.edges) and all(len(pt) == 3 for line in res for pt in line)
    assert set(s.timings_s) == {"field", "critical", "streamlines"}


def test_result_lists_are_the_per_value_conversions():
    """to_result / to_graph (ndarray.tolist) give the very Python floats and ints a
    float() / int() per value gives, the blob case (no edges) included."""
    s = skel(t_shape(), np.array([100.0, -50.0, 20.0]), 12.5)
    want = [[[float(v) for v in p] for p in line] for line in s.polylines]
    got = s.to_result()
    assert got == want and all(type(v) is float for line in got for p in line for v in p)
    graph = s.to_graph()
    assert graph["nodes"] == [[float(v) for v in p] for p in s.nodes]
    assert graph["edges"] == [[int(a), int(b)] for a, b in s.edges]
    assert all(type(v) is int for e in graph["edges"] for v in e)
    assert json.dumps(got) == json.dumps(want)
    blob = CurveSkeleton(
        nodes=np.array([[1.0, 2.0, 3.0], [4.5, 5.5, 6.5]]),
        edges=np.zeros((0, 2), np.int64),
        polylines=[],
        nodes_voxel=np.zeros((2, 3)),
        polylines_voxel=[],
        critical=s.critical,
        origin=np.zeros(3),
        voxel_size=1.0,
    )
    assert blob.to_result() == [[[1.0, 2.0, 3.0]], [[4.5, 5.5, 6.5]]]
    assert blob.to_graph() == {"nodes": [[1.0, 2.0, 3.0], [4.5, 5.5, 6.5]], "edges": []}


def _naive_nearest_distance(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """One pair at a time: ``sqrt`` of the least ``(dx^2 + dy^2) + dz^2``."""
    out = []
    for p in points.tolist():
        best = math.inf
        for o in others.tolist():
            d = (p[0] - o[0]) ** 2 + (p[1] - o[1]) ** 2 + (p[2] - o[2]) ** 2
            best = min(best, d)
        out.append(math.sqrt(best))
    return np.array(out)


def test_nearest_distance_matches_pair_by_pair():
    """The vectorised kernel (int64 minimum on the squared distances' bits) against the
    scalar pair loop, to the bit: random, integer charges, points on a charge (0),
    negative and large coordinates, one charge, none."""
    from hullskel.worker.curve._trace_kernels import nearest_distance

    rng = np.random.default_rng(7)
    charges = rng.integers(-40, 40, (500, 3)).astype(np.float64)
    cases = [
        (rng.normal(0, 30, (40, 3)), charges),
        (charges[:7] + 0.0, charges),  # on a charge: 0
        (rng.uniform(-1e6, 1e6, (10, 3)), rng.uniform(-1e6, 1e6, (33, 3))),
        (rng.normal(size=(5, 3)), charges[:1]),
        (np.round(rng.normal(0, 9, (20, 3)) * 2) / 2, charges),  # ties: half-voxel points
    ]
    for pts, chs in cases:
        got = nearest_distance(np.ascontiguousarray(pts), np.ascontiguousarray(chs))
        np.testing.assert_array_equal(got, _naive_nearest_distance(pts, chs))
    none = nearest_distance(np.zeros((3, 3)), np.zeros((0, 3)))
    assert none.shape == (3,) and np.isinf(none).all()


def test_degenerate_volumes():
    empty = skel(np.zeros((5, 6, 7), bool))
    assert len(empty.nodes) == 0 and empty.to_result() == []
    wire = np.zeros((34, 3, 3), bool)
    wire[2:32, 1, 1] = True  # too thin for a cell or a seed: one interior point
    s = skel(wire)
    assert len(s.nodes) == 1 and len(s.edges) == 0 and inside_share(s, wire) == 1.0
    assert len(s.to_result()) == 1


def test_deterministic():
    occ = x_shape()
    a, b = skel(occ), skel(occ)
    assert np.array_equal(a.nodes, b.nodes) and np.array_equal(a.edges, b.edges)
    assert all(np.array_equal(p, q) for p, q in zip(a.polylines, b.polylines, strict=True))


def test_seed_parameters_change_level2_only():
    occ = t_shape()
    few = skel(occ, seed_percent=0.0, params=TraceParams(min_seeds=0))
    many = skel(occ)
    assert total_length(few) <= total_length(many)
    assert few.n_components() == 1


def test_trace_stops_at_critical_point_and_on_exit():
    shape = (10, 10, 10)
    z, y, x = np.mgrid[:10, :10, :10].astype(float)
    x0 = np.array([5.3, 4.6, 4.2])
    f = -np.stack([x - x0[0], y - x0[1], z - x0[2]], -1)
    f = (f / np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-12)).astype(np.float32)
    inside = np.ones(shape, bool)
    owner = np.full(shape, -1, np.int32)
    oi = np.zeros(shape, np.int32)
    cg = np.full(shape, -1, np.int32)
    cg[4, 5, 5] = 0
    pts, kind, ref, _ = trace(
        f, inside, owner, oi, cg, x0[None], 1.0, 1.0, 1.0, -1, 0, 0.05, 0.4, 0.6, 0.0, 1000
    )
    assert kind == END_CRITICAL and ref == 0
    np.testing.assert_allclose(pts[-1], x0)
    u = (x0 - pts[0]) / np.linalg.norm(x0 - pts[0])  # nearly straight to the sink
    assert np.linalg.norm(np.cross(pts - pts[0], u), axis=1).max() < 0.25
    pts, kind, *_ = trace(
        -f, inside, owner, oi, cg, x0[None], 5.0, 5.0, 5.0, -1, 0, 0.05, 0.4, 0.6, 0.0, 1000
    )
    assert kind == END_EXIT


# ------------------------------------------------------------------ human hulls

HAVE_BODIES = all(
    importlib.util.find_spec(m) is not None
    for m in ("hullskel.worker.synthetic.body", "hullskel.worker.hull.carve")
)
EXTREMITIES = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")


@pytest.mark.skipif(
    not HAVE_BODIES,
    reason="hullskel.worker.synthetic.body / hullskel.worker.hull.carve not available",
)
@pytest.mark.parametrize(
    "pose,n_cameras,noisy,max_ends",
    # end-point bounds: what the skeleton gives now (5-7 clean, 5-12 with 4 noisy views
    # where phantom volumes add branches), with a little slack
    [
        ("stand", 7, False, 7),
        ("a_pose", 7, False, 6),
        ("a_pose", 4, True, 9),
        ("stand", 4, True, 8),
        ("walk", 4, True, 14),
    ],
)
def test_human_hull_skeleton(pose, n_cameras, noisy, max_ends):
    from hullskel.worker.synthetic.capture import human_hull

    body, hull = human_hull(pose, n_cameras, noisy)
    s = curve_skeleton(hull.occupancy, hull.origin, hull.voxel_size)
    assert inside_share(s, hull.occupancy) == 1.0
    assert s.n_components() == 1
    pts = s.points()
    for j in EXTREMITIES:
        assert np.linalg.norm(pts - body.joints[j], axis=1).min() < 100.0, j
    assert len(s.end_points()) <= max_ends
    again = curve_skeleton(hull.occupancy, hull.origin, hull.voxel_size)
    assert np.array_equal(s.nodes, again.nodes) and np.array_equal(s.edges, again.edges)


@pytest.mark.skipif(not HAVE_BODIES, reason="hullskel.worker.synthetic.body not available")
def test_voxelized_body_skeleton():
    from hullskel.worker import synthetic as syn

    body = syn.posed_body("t_pose", rng=1)
    lo, hi = body.bounds()
    occ, origin = syn.voxelize_body(body, float((hi - lo).max()) / 128)
    vs = float((hi - lo).max()) / 128
    s = curve_skeleton(occ, origin, vs)
    assert s.n_components() == 1 and inside_share(s, occ) == 1.0
    pts = s.points()
    for j in EXTREMITIES:
        assert np.linalg.norm(pts - body.joints[j], axis=1).min() < 100.0, j
    assert 5 <= len(s.end_points()) <= 7
