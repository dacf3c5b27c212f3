"""Torso point (section 5.1): centre of gravity, refined centroid, density-guided snap."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hullskel.worker.rigid.torso import (
    box_density,
    centre_of_gravity,
    surface_distance,
    torso_point,
    trunk_axis,
)
from hullskel.worker.synthetic.body import posed_body
from hullskel.worker.synthetic.render import voxelize_body


@dataclass
class _Hull:
    occupancy: np.ndarray
    origin: np.ndarray
    voxel_size: float


def _bone_points(joints, step=10.0):
    chains = [
        ("head", "neck", "torso"),
        ("torso", "left_hip", "left_knee", "left_ankle"),
        ("torso", "right_hip", "right_knee", "right_ankle"),
        ("neck", "left_shoulder", "left_elbow", "left_wrist"),
        ("neck", "right_shoulder", "right_elbow", "right_wrist"),
    ]
    out = []
    for ch in chains:
        for a, b in zip(ch[:-1], ch[1:], strict=True):
            n = max(int(np.linalg.norm(joints[b] - joints[a]) / step), 1)
            out.append(joints[a] + np.linspace(0, 1, n + 1)[:, None] * (joints[b] - joints[a]))
    return np.unique(np.concatenate(out).round(3), axis=0)


def test_centre_of_gravity_of_a_box():
    occ = np.zeros((5, 6, 7), bool)
    occ[1:4, 2:4, 3:6] = True
    c = centre_of_gravity(occ, np.array([10.0, 20.0, 30.0]), 2.0)
    assert np.allclose(c, [10 + 2 * 4, 20 + 2 * 2.5, 30 + 2 * 2])
    with pytest.raises(ValueError):
        centre_of_gravity(np.zeros((2, 2, 2), bool), np.zeros(3), 1.0)


def test_box_density_matches_direct_count():
    rng = np.random.default_rng(0)
    occ = rng.random((20, 21, 22)) < 0.3
    pts = rng.uniform(0, 20, (30, 3))
    dens = box_density(occ, np.zeros(3), 1.0, pts, 3.0)
    for p, d in zip(pts, dens, strict=True):
        ix, iy, iz = np.rint(p).astype(int)
        sub = occ[max(iz - 3, 0) : iz + 4, max(iy - 3, 0) : iy + 4, max(ix - 3, 0) : ix + 4]
        assert d == pytest.approx(sub.sum() / 343.0)


@pytest.mark.parametrize("pose", ["a_pose", "stoop", "kick"])
def test_torso_on_the_trunk_even_when_the_cog_leaves_the_body(pose):
    body = posed_body(pose)
    occ, origin = voxelize_body(body, 20.0)
    pts = _bone_points(body.joints)
    cog = centre_of_gravity(occ, origin, 20.0)
    dens = box_density(occ, origin, 20.0, pts, 0.07 * 1750)
    p, i = torso_point(pts, cog, 0.15 * 1750, density=dens)
    assert np.allclose(p, pts[i])
    j = body.joints
    # on the trunk: closer to the torso-neck-hip region than to any limb's far joints
    assert np.linalg.norm(p - j["torso"]) < 0.15 * 1750
    for far in ("left_knee", "right_knee", "left_elbow", "right_elbow"):
        assert np.linalg.norm(p - j["torso"]) < np.linalg.norm(p - j[far])


def test_surface_distance_is_the_inscribed_radius():
    """Inside a 21-voxel cube the distance to the nearest boundary voxel is the distance
    to the nearest face less half a voxel (boundary voxel centres lie half a voxel in);
    the grid's own faces count as outside."""
    occ = np.zeros((25, 25, 25), bool)
    occ[2:23, 2:23, 2:23] = True
    pts = np.array([[12.0, 12.0, 12.0], [12.0, 12.0, 5.0], [4.0, 12.0, 12.0]]) * 2.0
    d = surface_distance(occ, np.zeros(3), 2.0, pts)
    assert d == pytest.approx([2.0 * 10, 2.0 * 3, 2.0 * 2])
    full = np.ones((5, 5, 5), bool)
    assert surface_distance(full, np.zeros(3), 1.0, [[2.0, 2.0, 2.0]])[0] == pytest.approx(2.0)


@pytest.mark.parametrize("axis", [[0, 0, 1.0], [1.0, 0, 0], [0.6, 0.8, 0]])
def test_trunk_axis_follows_the_thickest_part_of_a_body(axis):
    """The trunk is the thickest part: its axis comes out of the skeleton's thickest
    points whichever way the body lies (a body turned so that its head-to-pelvis line
    is ``axis``), not from the limbs."""
    body = posed_body("t_pose")
    axis = np.asarray(axis) / np.linalg.norm(axis)
    # rotate z onto axis
    v = np.cross([0, 0, 1.0], axis)
    c = float(axis[2])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    R = np.eye(3) + K + K @ K / (1 + c) if c > -0.999 else np.diag([1.0, -1, -1])
    occ, origin = voxelize_body(body, 20.0)
    pts = _bone_points(body.joints)
    th = surface_distance(occ, origin, 20.0, pts)
    centre, a = trunk_axis((R @ pts.T).T, th)
    assert abs(float(a @ axis)) > 0.95
    assert np.linalg.norm(centre - R @ body.joints["torso"]) < 250.0
