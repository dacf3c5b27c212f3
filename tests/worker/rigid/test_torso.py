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


def _random_grids():
    """Random volumes of several shapes and fills, with the edge cases: empty, full, one
    voxel, one voxel thick, a blob touching the grid's faces."""
    rng = np.random.default_rng(11)
    grids = [
        np.zeros((4, 5, 6), bool),
        np.ones((4, 5, 6), bool),
        np.ones((1, 1, 1), bool),
        np.ones((1, 7, 3), bool),
        np.pad(np.ones((3, 3, 3), bool), 2),
    ]
    for shape, fill in [
        ((9, 7, 8), 0.3),
        ((12, 10, 6), 0.7),
        ((5, 16, 9), 0.95),
        ((2, 3, 30), 0.5),
    ]:
        grids.append(rng.random(shape) < fill)
    z, y, x = np.mgrid[:20, :18, :16]
    grids.append((z - 9.5) ** 2 / 64 + (y - 8) ** 2 / 30 + (x - 7) ** 2 / 20 < 1.0)
    return grids


def test_voxel_lists_match_naive():
    from hullskel.worker.rigid.torso import boundary_voxels, occupied_xyz
    from naive_rigid import boundary_voxels as naive_boundary
    from naive_rigid import occupied_xyz as naive_occupied

    for occ in _random_grids():
        xyz = occupied_xyz(occ)
        assert xyz.dtype == np.float64 and xyz.shape[1] == 3
        assert np.array_equal(xyz, naive_occupied(occ))
        assert np.array_equal(xyz, np.column_stack(np.nonzero(occ)[::-1]).astype(float))
        assert np.array_equal(boundary_voxels(occ), naive_boundary(occ))
        assert np.array_equal(boundary_voxels(occ, xyz), naive_boundary(occ))


def test_surface_distance_matches_naive_exactly():
    from hullskel.worker.rigid.torso import boundary_voxels
    from naive_rigid import surface_distance as naive_distance
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(12)
    origin = np.array([-3.0, 2.0, 0.5])
    for occ in _random_grids():
        shape = np.array(occ.shape[::-1], float)
        pts = np.concatenate(
            [
                rng.uniform(-0.5, 1.0, (40, 3)) * shape,  # inside the grid
                rng.uniform(-1.0, 2.0, (10, 3)) * shape,  # outside it too
                rng.integers(0, occ.shape[::-1], (10, 3)).astype(float),  # voxel centres
                rng.integers(0, occ.shape[::-1], (10, 3)) + 0.5,  # halfway between: ties
            ]
        )
        world = origin + 2.5 * pts
        fast = surface_distance(occ, origin, 2.5, world)
        assert np.array_equal(fast, naive_distance(occ, origin, 2.5, world))
        bnd = boundary_voxels(occ)
        if len(bnd):  # the k-d tree the shell search replaced gives the very same numbers
            d, _ = cKDTree(bnd).query((world - origin) / 2.5, k=1)
            assert np.array_equal(fast, d * 2.5)
    assert surface_distance(np.ones((3, 3, 3), bool), origin, 1.0, np.zeros((0, 3))).shape == (0,)


def test_summed_area_table_matches_counts():
    from hullskel.worker.rigid.torso import summed_area_table
    from naive_rigid import box_count

    rng = np.random.default_rng(13)
    for occ in _random_grids():
        sat = summed_area_table(occ)
        nz, ny, nx = occ.shape
        assert sat.shape == (nz + 1, ny + 1, nx + 1) and sat.dtype == np.int32
        for _ in range(20):
            z, y, x = rng.integers(0, nz + 1), rng.integers(0, ny + 1), rng.integers(0, nx + 1)
            assert sat[z, y, x] == box_count(occ, 0, z, 0, y, 0, x)
        # cubes anywhere, also beyond the grid, with and without the shared table
        pts = rng.uniform(-3, 3 + max(occ.shape), (30, 3))
        for half in (1.0, 2.4, 5.0):
            a = box_density(occ, np.zeros(3), 1.0, pts, half)
            assert np.array_equal(a, box_density(occ, np.zeros(3), 1.0, pts, half, sat))
            h = max(int(round(half)), 1)
            for p, v in zip(np.rint(pts).astype(int), a, strict=True):
                x0, y0, z0 = p - h
                x1, y1, z1 = p + h + 1
                assert v == box_count(occ, z0, z1, y0, y1, x0, x1) / (2 * h + 1) ** 3


def test_surface_distance_far_and_non_finite_points():
    from naive_rigid import surface_distance as naive_distance

    occ = np.zeros((6, 6, 6), bool)
    occ[2:4, 2:4, 2:4] = True
    far = np.array([[1e6, -3e5, 2.0], [-50.0, 2.5, 2.5], [2.5, 2.5, 400.0]])
    assert np.array_equal(
        surface_distance(occ, np.zeros(3), 1.0, far), naive_distance(occ, np.zeros(3), 1.0, far)
    )
    with pytest.raises(ValueError):
        surface_distance(occ, np.zeros(3), 1.0, [[np.nan, 0.0, 0.0]])
