"""Joint placement helpers (section 5.3): stepping, eq. 5, lengths, the foot cue."""

from __future__ import annotations

import numpy as np
import pytest
from hullskel.worker.rigid.joints import (
    LENGTH_RATIOS,
    SEGMENT_NAMES,
    arm_correction,
    chest_lateral,
    foot_direction,
    segment_lengths,
    step_along,
)
from naive_rigid import step_along as naive_step_along


@pytest.mark.parametrize("seed", range(5))
def test_step_along_matches_naive(seed):
    rng = np.random.default_rng(seed)
    path = np.cumsum(rng.normal(0, 1, (30, 3)) + [0, 0, 1.0], axis=0)
    origin = path[0] + rng.normal(0, 0.5, 3)
    for length in (0.5, 2.0, 5.0, 9.0):
        p, _, ok = step_along(path, origin, length)
        q = naive_step_along(path, origin, length)
        assert np.linalg.norm(p - q) < 1e-3
        if ok and np.linalg.norm(path[0] - origin) < length:
            assert np.linalg.norm(p - origin) == pytest.approx(length, abs=1e-6)


def test_step_along_interpolates_and_reports_short_paths():
    path = np.array([[0, 0, 0], [0, 0, 1.0], [0, 0, 2.0]])
    p, k, ok = step_along(path, path[0], 1.5)
    assert ok and np.allclose(p, [0, 0, 1.5]) and k == 1
    p, _, ok = step_along(path, path[0], 5.0)
    assert not ok and np.allclose(p, path[-1])
    p, _, ok = step_along(np.zeros((0, 3)), np.ones(3), 1.0)
    assert not ok and np.allclose(p, 1.0)


def test_arm_correction_moves_junction_to_neck_and_keeps_wrist():
    arm = np.column_stack([np.linspace(0, 10, 11), np.zeros(11), np.zeros(11)])
    neck = np.array([0, 0, 3.0])
    out = arm_correction(arm, neck)
    assert np.allclose(out[0], neck)
    assert np.allclose(out[-1], arm[-1])
    assert np.allclose(out[5], arm[5] + 0.5 * neck)  # l/L = 1/2 (eq. 5)


def test_segment_lengths_given_and_ratios():
    out = segment_lengths(1000.0, {"hip_knee": 420.0, "neck_head": 0})
    assert set(out) == set(SEGMENT_NAMES)
    assert out["hip_knee"] == 420.0
    assert out["neck_head"] == pytest.approx(1000 * LENGTH_RATIOS["neck_head"])


def test_foot_direction_points_to_the_toes():
    occ = np.zeros((40, 40, 40), bool)
    occ[10:35, 18:22, 18:22] = True  # shank along z (voxel units, origin 0)
    occ[5:10, 16:34, 17:23] = True  # foot reaching +y more than -y
    ankle = np.array([20.0, 20.0, 10.0])
    knee = np.array([20.0, 20.0, 30.0])
    f = foot_direction(occ, np.zeros(3), 1.0, ankle, knee, 12.0)
    assert f[1] > 2.0 and abs(f[0]) < 0.5 and abs(f[2]) < 1e-9
    assert not np.any(foot_direction(np.zeros_like(occ), np.zeros(3), 1.0, ankle, knee, 5.0))


def test_chest_lateral_is_the_long_axis_of_the_chest_section():
    occ = np.zeros((60, 40, 40), bool)
    z, y, x = np.mgrid[:60, :40, :40]
    c = 20.0
    ang = np.radians(30.0)  # chest turned 30 degrees about the axis
    u = (x - c) * np.cos(ang) + (y - c) * np.sin(ang)
    v = -(x - c) * np.sin(ang) + (y - c) * np.cos(ang)
    occ[(u / 12.0) ** 2 + (v / 7.0) ** 2 <= 1.0] = True  # an elliptic trunk along z
    neck = np.array([c, c, 50.0])
    lat, ratio = chest_lateral(occ, np.zeros(3), 1.0, neck, np.array([0, 0, 1.0]), 100.0)
    assert ratio > 1.4
    assert abs(abs(lat @ [np.cos(ang), np.sin(ang), 0.0]) - 1.0) < 0.02
    assert abs(lat[2]) < 1e-9
    round_ = np.zeros_like(occ)
    round_[(x - c) ** 2 + (y - c) ** 2 <= 100] = True
    assert chest_lateral(round_, np.zeros(3), 1.0, neck, np.array([0, 0, 1.0]), 100.0)[1] < 1.1
    empty = chest_lateral(np.zeros_like(occ), np.zeros(3), 1.0, neck, np.array([0, 0, 1.0]), 100.0)
    assert not np.any(empty[0]) and empty[1] == 1.0


def test_voxels_near_matches_naive():
    from hullskel.worker.rigid.joints import _voxels_near
    from naive_rigid import voxels_near as naive_voxels_near

    rng = np.random.default_rng(21)
    origin = np.array([10.0, -4.0, 3.0])
    for shape, fill in [((9, 7, 8), 0.4), ((12, 10, 6), 0.8), ((1, 5, 4), 1.0), ((3, 3, 3), 0.0)]:
        occ = rng.random(shape) < fill
        for _ in range(15):
            centre = origin + rng.uniform(-6.0, 3.0 + 2.0 * max(shape), 3)
            radius = float(rng.uniform(0.0, 8.0))
            fast = _voxels_near(occ, origin, 2.0, centre, radius)
            assert fast.shape[1] == 3
            assert np.array_equal(fast, naive_voxels_near(occ, origin, 2.0, centre, radius))
