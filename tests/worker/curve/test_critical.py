"""hullskel.worker.curve.critical: zeros of sampled fields, their kinds, against analytic answers and
a brute-force search."""

from __future__ import annotations

import numpy as np
import pytest
from hullskel.worker.curve.critical import (
    ATTRACTING,
    REPELLING,
    SADDLE,
    _merge,
    candidate_cells,
    classify,
    classify_all,
    critical_points,
)
from naive_field import box, naive_critical_points, naive_unit_field, sphere


def linear_field(a: np.ndarray, x0, shape=(9, 8, 10)) -> np.ndarray:
    """F(p) = A (p - x0) sampled at voxel centres, (nz, ny, nx, 3)."""
    z, y, x = np.mgrid[: shape[0], : shape[1], : shape[2]].astype(np.float64)
    d = np.stack([x - x0[0], y - x0[1], z - x0[2]], axis=-1)
    return d @ np.asarray(a, dtype=np.float64).T


CASES = {
    "sink": (-np.eye(3), ATTRACTING),
    "source": (np.eye(3), REPELLING),
    "saddle_1out": (np.diag([1.0, -1.0, -2.0]), SADDLE),
    "saddle_2out": (np.diag([1.0, 0.5, -1.0]), SADDLE),
    "spiral_sink": (np.array([[-1.0, -2.0, 0.0], [2.0, -1.0, 0.0], [0.0, 0.0, -0.5]]), ATTRACTING),
    "sheared_saddle": (np.array([[1.0, 0.7, 0.0], [0.0, -1.0, 0.3], [0.2, 0.0, -0.5]]), SADDLE),
}


@pytest.mark.parametrize("name", list(CASES))
def test_linear_fields_known_zero_and_kind(name):
    a, kind = CASES[name]
    x0 = np.array([4.37, 3.61, 5.22])
    f = linear_field(a, x0)
    cp = critical_points(f, np.ones(f.shape[:3], bool))
    assert len(cp) == 1
    np.testing.assert_allclose(cp.positions[0], x0, atol=1e-6)  # trilinear is exact here
    assert cp.kinds[0] == kind
    np.testing.assert_allclose(
        np.sort(cp.eigenvalues[0].real), np.sort(np.linalg.eigvals(a).real), atol=1e-8
    )


def test_saddle_exits_are_the_unstable_eigenvectors():
    f = linear_field(np.diag([2.0, -1.0, -1.0]), [4.5, 3.5, 4.5])
    cp = critical_points(f, np.ones(f.shape[:3], bool))
    dirs = cp.outgoing_directions(0)
    assert len(dirs) == 2
    np.testing.assert_allclose(np.abs(dirs[0]), [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(dirs[0], -dirs[1])
    f2 = linear_field(np.diag([1.0, 0.5, -1.0]), [4.5, 3.5, 4.5])
    assert len(critical_points(f2, np.ones(f2.shape[:3], bool)).outgoing_directions(0)) == 4


def test_periodic_field_against_brute_force():
    # F = (sin x', sin y', sin z') with several zeros of every kind in the grid
    shape = (9, 8, 10)
    z, y, x = np.mgrid[: shape[0], : shape[1], : shape[2]].astype(np.float64)
    w = 2 * np.pi / 7.3
    f = np.stack([np.sin(w * (x - 0.4)), -np.sin(w * (y - 0.7)), np.sin(w * (z - 0.2))], -1)
    inside = np.ones(shape, bool)
    cp = critical_points(f, inside)
    ref = naive_critical_points(f, inside, samples=25, tol=0.06)
    assert len(cp) == len(ref) > 4
    d = np.linalg.norm(cp.positions[:, None] - ref[None], axis=-1).min(axis=1)
    assert d.max() < 1.0 / 24 * np.sqrt(3)  # within one brute-force lattice step
    # kinds from the analytic Jacobian diag(w cos, -w cos, w cos) at each zero
    p = cp.positions
    signs = np.sign(
        np.stack(
            [
                np.cos(w * (p[:, 0] - 0.4)),
                -np.cos(w * (p[:, 1] - 0.7)),
                np.cos(w * (p[:, 2] - 0.2)),
            ],
            1,
        )  # fmt: skip
    )
    want = np.where((signs < 0).all(1), ATTRACTING, np.where((signs > 0).all(1), REPELLING, SADDLE))
    assert np.array_equal(cp.kinds, want)


def test_cells_with_an_outside_corner_are_skipped():
    f = linear_field(-np.eye(3), [4.5, 3.5, 4.5])
    inside = np.ones(f.shape[:3], bool)
    inside[5, 4, 5] = False  # a corner of the cell holding the zero
    assert len(critical_points(f, inside)) == 0
    assert len(candidate_cells(f, inside)) == 0


def test_no_zero_no_points():
    f = np.zeros((6, 6, 6, 3))
    f[..., 0] = 1.0
    assert len(critical_points(f, np.ones((6, 6, 6), bool))) == 0


def test_zero_on_shared_face_reported_once():
    # zero exactly on a voxel centre: 8 cells touch it, one point comes back
    f = linear_field(-np.eye(3), [4.0, 3.0, 5.0])
    cp = critical_points(f, np.ones(f.shape[:3], bool))
    assert len(cp) == 1
    np.testing.assert_allclose(cp.positions[0], [4.0, 3.0, 5.0], atol=1e-9)


def test_repulsive_field_of_solids():
    # a sphere: one attracting point near its centre; a box: a sink on each half
    occ = sphere(6.0)
    cp = critical_points(naive_unit_field(occ), occ)
    assert (cp.kinds == ATTRACTING).sum() == 1
    c = (np.array(occ.shape[::-1]) - 1) / 2 + np.array([0.3, 0.2, -0.1])
    assert np.linalg.norm(cp.positions[cp.kinds == ATTRACTING][0] - c) < 1.0
    occ = box(16, 8, 6, 1)
    v = naive_unit_field(occ)
    cp = critical_points(v, occ)
    ref = naive_critical_points(v, occ, samples=17, tol=0.1)
    assert len(cp) >= 1 and len(ref) >= 1
    d = np.linalg.norm(cp.positions[:, None] - ref[None], axis=-1).min(axis=1)
    assert d.max() < 0.2


def test_classify():
    assert classify(-np.eye(3))[0] == ATTRACTING
    assert classify(np.eye(3))[0] == REPELLING
    kind, w, v = classify(np.diag([-3.0, 2.0, -1.0]))
    assert kind == SADDLE and w[0].real == 2.0
    np.testing.assert_allclose(np.abs(v[:, 0].real), [0, 1, 0])


def test_classify_all_matches_one_call_each():
    rng = np.random.default_rng(7)
    jac = rng.normal(size=(40, 3, 3))  # real and complex eigenvalues mixed
    jac[:5] = [a for a, _ in list(CASES.values())[:5]]
    kinds, w, v = classify_all(jac)
    for k in range(len(jac)):
        kind, wk, vk = classify(jac[k])
        assert kinds[k] == kind
        np.testing.assert_array_equal(w[k], wk)
        np.testing.assert_array_equal(v[k], vk)
    kinds, w, v = classify_all(np.zeros((0, 3, 3)))
    assert kinds.shape == (0,) and w.shape == (0, 3) and v.shape == (0, 3, 3)


def test_merge_keeps_the_first_of_each_close_group():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 4, size=(200, 3))
    keep = []  # the rule as written out in Python: farther than 0.5 from every kept one
    for i in range(len(pos)):
        if all(np.linalg.norm(pos[i] - pos[j]) >= 0.5 for j in keep):
            keep.append(i)
    np.testing.assert_array_equal(_merge(pos, 0.5), keep)
    assert len(_merge(np.zeros((0, 3)), 0.5)) == 0
