"""Tests for hullskel.worker.synthetic.meshes: the renderer, MakeHuman, CesiumMan, Vlasic and
mesh_capture.  Body tests skip when ../shared/data (beside the repo) lacks their data."""

from __future__ import annotations

import numpy as np
import pytest
from hullskel.worker.hull.camera import Camera as RigCamera
from hullskel.worker.joint_set import BONES, JOINT_NAMES, segment_lengths_of
from hullskel.worker.synthetic._common import _rot_z
from hullskel.worker.synthetic.body import Subject
from hullskel.worker.synthetic.meshes import data_available, mesh_capture
from hullskel.worker.synthetic.meshes import vlasic as vl
from hullskel.worker.synthetic.meshes.geom import boundary_edge_count, points_in_mesh
from hullskel.worker.synthetic.meshes.mesh_render import (
    Camera,
    project_triangles,
    rasterize,
    rasterize_bruteforce,
    render_mask,
)
from hullskel.worker.synthetic.rigs import look_at, ring_rig

needs_mh = pytest.mark.skipif(
    not data_available("makehuman"), reason="shared MakeHuman / DeepMimic data absent"
)
needs_cm = pytest.mark.skipif(not data_available("cesiumman"), reason="shared CesiumMan absent")
needs_vl = pytest.mark.skipif(not data_available("vlasic"), reason="shared Vlasic meshes absent")

LIMB_BONES = [b for b in BONES if b[0] not in ("torso", "neck")]  # rigid in every pose


@pytest.fixture(scope="module")
def mh():
    from hullskel.worker.synthetic.meshes import makehuman

    return makehuman()


@pytest.fixture(scope="module")
def cm():
    from hullskel.worker.synthetic.meshes import cesiumman

    return cesiumman()


@pytest.fixture(scope="module")
def dm():
    from hullskel.worker.synthetic.meshes.capture import deepmimic_character, deepmimic_clip

    return deepmimic_character(), deepmimic_clip


def _joints(J) -> np.ndarray:
    return np.array([J[k] for k in JOINT_NAMES])


def _limb_lengths(J) -> np.ndarray:
    return np.array([np.linalg.norm(J[a] - J[b]) for a, b in LIMB_BONES])


# ----------------------------------------------------------------------- small meshes


def _cube(c=(0, 0, 0), s=100.0):
    V = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * s / 2
    F = np.array(
        [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
         [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]]
    )  # fmt: skip
    return V + np.asarray(c, float), F


def _torus(R=300.0, r=110.0, nu=20, nv=10, centre=(0.0, 0.0, 900.0), tilt_deg=55.0):
    """A closed torus wound outwards (counter-clockwise seen from outside): a concave mesh
    whose projection overlaps itself."""
    u, v = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv)
    u, v = u.ravel(), v.ravel()
    P = np.stack(
        [(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], 1
    )
    F = []
    for i in range(nu):
        for j in range(nv):
            a, b = j * nu + i, j * nu + (i + 1) % nu
            c, d = ((j + 1) % nv) * nu + i, ((j + 1) % nv) * nu + (i + 1) % nu
            F += [(a, b, d), (a, d, c)]
    F = np.array(F)
    ring = np.stack([np.cos(u), np.sin(u), 0 * u], 1) * R
    n = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    out = P[F].mean(1) - ring[F].mean(1)  # away from the tube's core line
    flip = np.einsum("ij,ij->i", n, out) < 0
    F[flip] = F[flip][:, ::-1]
    c, s = np.cos(np.radians(tilt_deg)), np.sin(np.radians(tilt_deg))
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return P @ Rx.T + np.asarray(centre), F


def _ray_twin(cam: Camera, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Brute-force pixel-centre twin (no distortion): a pixel is set when the 3-D ray through
    its centre hits a triangle in front of the camera (Moller-Trumbore, every pixel x every
    triangle)."""
    assert not cam.dist.any()
    vv, uu = np.mgrid[0 : cam.height, 0 : cam.width]
    pix = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], 1).astype(float)
    D = pix @ np.linalg.inv(cam.K).T @ cam.R  # world directions (rows), camera at cam.centre
    o = cam.centre
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = v1 - v0, v2 - v0
    hit = np.zeros(len(D), bool)
    tv = o - v0  # (T, 3)
    qv = np.cross(tv, e1)
    for k in range(0, len(D), 1024):
        d = D[k : k + 1024, None, :]  # (P, 1, 3)
        pv = np.cross(d, e2[None])  # (P, T, 3)
        det = np.einsum("ptj,tj->pt", pv, e1)
        inv = np.where(np.abs(det) > 1e-12, 1.0 / np.where(det == 0, 1.0, det), 0.0)
        u = np.einsum("ptj,tj->pt", pv, tv) * inv
        v = np.einsum("pj,tj->pt", d[:, 0], qv) * inv
        t = np.einsum("tj,tj->t", qv, e2)[None] * inv
        hit[k : k + 1024] = ((u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (inv != 0)).any(1)
    return hit.reshape(cam.height, cam.width)


def _small_camera(dist=(0, 0, 0, 0, 0)):
    R, t = look_at([1500.0, -900.0, 1300.0], [0.0, 0.0, 900.0])
    return Camera("c", [[300, 0, 79.5], [0, 300, 59.5], [0, 0, 1]], dist, R, t, 160, 120)


# ----------------------------------------------------------------------- renderer


def test_rasterizer_matches_bruteforce():
    rng = np.random.default_rng(1)
    tri = rng.uniform(-50, 700, (300, 1, 2)) + rng.uniform(-40, 40, (300, 3, 2))
    assert (rasterize(tri, 640, 480) == rasterize_bruteforce(tri, 640, 480)).all()


@pytest.mark.parametrize("mesh", ["torus", "cube"])
def test_render_matches_a_pixel_centre_ray_twin(mesh):
    V, F = _torus() if mesh == "torus" else _cube((40.0, -30.0, 900.0), 350.0)
    assert boundary_edge_count(F) == 0
    cam = _small_camera()
    m = render_mask(cam, V, F)  # culled scanline fill
    twin = _ray_twin(cam, V, F)
    assert m.sum() > 1500, m.sum()
    assert (m == twin).all(), int((m ^ twin).sum())
    # the torus hole shows: the silhouette is not simply connected
    if mesh == "torus":
        import cv2

        n, _ = cv2.connectedComponents((~m).astype(np.uint8))
        assert n >= 3


def test_render_with_distortion_matches_bruteforce_and_cv2():
    V, F = _torus()
    cam = _small_camera((-0.2, 0.05, 0.001, -0.001, 0.01))
    m = render_mask(cam, V, F)
    ref = rasterize_bruteforce(project_triangles(cam, V, F), cam.width, cam.height)  # no cull
    assert (m == ref).all()
    assert (m == render_mask(cam, V, F, use_cv2=True)).all()


def test_rig_cameras_render_like_their_own_projection():
    """A hull.camera.Camera renders as the renderer's own camera; vertices project alike."""
    rig = ring_rig(3, rng=2, distortion=True)
    V, F = _torus()
    for c in rig.cameras:
        assert isinstance(c, RigCamera)
        mine = Camera.from_rig_camera(c)
        assert (render_mask(c, V, F) == render_mask(mine, V, F)).all()
        assert np.abs(mine.project(V) - c.project(V)).max() < 1e-6


def test_cube_silhouette_and_near_plane():
    cam = Camera(
        "c", [[500, 0, 320], [0, 500, 240], [0, 0, 1]], [0] * 5, np.eye(3), [0, 0, 0], 640, 480
    )
    V, F = _cube((0, 0, 1000), 200)
    m = render_mask(cam, V, F, cull=False)
    side = 500 * 200 / 900  # the near face (200 mm at 900 mm) is the silhouette: 111 px square
    assert abs(m.sum() - side**2) < 4 * side, m.sum()
    V2, F2 = _cube((0, 0, 40), 200)  # straddles the near plane: clipped, covers the centre
    m2 = render_mask(cam, V2, F2, near=10.0, cull=False)
    assert m2[240, 320] and m2.mean() > 0.5
    V3, F3 = _cube((0, 0, -1000), 200)  # wholly behind the camera: nothing
    assert not render_mask(cam, V3, F3).any()


def test_distortion_fold_guard():
    cam = Camera(
        "c", [[620, 0, 320], [0, 620, 240], [0, 0, 1]], [-0.25, 0, 0, 0, 0], np.eye(3),
        [0, 0, 0], 640, 480,
    )  # fmt: skip
    # r = 2 (63 deg off-axis): the raw polynomial r (1 - 0.25 r^2) = 0 folds it onto the
    # principal point; the guard keeps it outside the image
    assert cam.project(np.array([[2000.0, 0, 1000.0]]))[0, 0] > 640
    V = np.array([[2000.0, -100, 1000], [2600, -100, 1000], [2000, 100, 1000]])
    assert not render_mask(cam, V, np.array([[0, 1, 2]]), cull=False)[230:250, 310:330].any()


def test_points_in_mesh_on_a_cube():
    V, F = _cube((0, 0, 0), 100.0)
    share = points_in_mesh(np.array([[0, 0, 0], [10, -20, 30], [80, 0, 0], [0, 0, -51]]), V, F)
    assert (share == [1, 1, 0, 0]).all()


# ----------------------------------------------------------------------- MakeHuman


@needs_mh
def test_makehuman_truth_inside_and_limbs_rigid(mh, dm):
    ch, clip = dm
    lengths = []
    for name, fr in (("walk", 5), ("cartwheel", 80), ("crawl", 60)):
        V, J, _ = mh.pose_deepmimic(ch, clip(name).frames[fr], 1750.0)
        assert (points_in_mesh(_joints(J), V, mh.F, n_rays=3) > 0.5).all(), name
        assert V[:, 2].min() >= -1e-6
        lengths.append(_limb_lengths(J))
    assert np.ptp(np.array(lengths), axis=0).max() < 1e-6  # limb segments are rigid
    V, J = mh.rest(1750.0)
    assert boundary_edge_count(mh.F) == 0
    assert abs(V[:, 2].max() - 1750.0) < 1e-6 and abs(V[:, 2].min()) < 1e-6
    assert 0.925 < J["head"][2] / 1750 < 0.945
    assert 0.09 < np.linalg.norm(J["left_hip"] - J["right_hip"]) / 1750 < 0.105
    assert J["left_hip"][0] > J["right_hip"][0]  # faces -Y after the Y-up turn, left is +x


@needs_mh
def test_makehuman_retarget_follows_deepmimic(mh, dm):
    from hullskel.worker.synthetic.meshes.makehuman import retarget_direction_errors

    ch, clip = dm
    for name, fr in (("walk", 12), ("punch", 30)):
        err = retarget_direction_errors(mh, ch, clip(name).frames[fr])
        assert max(err.values()) < 1e-3, err


# ----------------------------------------------------------------------- CesiumMan


@needs_cm
def test_cesiumman_bind_truth_inside_and_limbs_rigid(cm):
    V, J = cm.pose(None)
    assert np.abs(V / 1000 - (cm.V_bind - [0, 0, cm.floor_z])).max() < 1e-6  # bind = bind mesh
    # glTF splits vertices at texture seams: closed once welded by position, and the seams
    # stay shut when posed (duplicates carry the same skinning)
    assert boundary_edge_count(cm.F) > 0
    _, weld = np.unique(np.round(cm.V_bind, 6), axis=0, return_inverse=True)
    assert boundary_edge_count(weld.ravel()[cm.F]) == 0
    V1, _ = cm.pose(0.7)
    order = np.argsort(weld.ravel(), kind="stable")
    first = np.searchsorted(weld.ravel()[order], weld.ravel())
    assert np.abs(V1 - V1[order[first]]).max() < 1e-9
    lengths = [_limb_lengths(J)]
    for t in (0.3, 1.2):
        V, J = cm.pose(t)
        assert (points_in_mesh(_joints(J), V, cm.F, n_rays=3) > 0.5).all(), t
        lengths.append(_limb_lengths(J))
    # 0.3 um seen: the clip's keys are float32 (its scale keys are not exactly 1)
    assert np.ptp(np.array(lengths), axis=0).max() < 1e-3
    assert J["left_hip"][1] > J["right_hip"][1]  # faces +x, left is +y


# ----------------------------------------------------------------------- captures


@needs_mh
def test_mesh_capture_like_make_capture():
    cap = mesh_capture("makehuman", "walk:0.3", n_cameras=7, seed=3, stature=1800.0)
    assert cap.rig.names == [f"cam{i}" for i in range(1, 8)]
    assert set(cap.joints) == set(JOINT_NAMES)
    assert set(cap.truth["segment_lengths"]) == set(Subject().segment_lengths())
    assert cap.truth["segment_lengths"] == pytest.approx(segment_lengths_of(cap.joints))
    hm = 0.5 * (cap.joints["left_hip"] + cap.joints["right_hip"])
    assert np.abs(hm[:2]).max() < 1e-6  # centred on the ring's axis
    for c in cap.rig.cameras:  # whole body in view; every truth joint inside every mask
        m = cap.silhouettes[c.name]
        assert m.dtype == bool and m.shape == (c.height, c.width)
        assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())
        uv = np.round(c.project(_joints(cap.joints))).astype(int)
        assert m[uv[:, 1], uv[:, 0]].all(), c.name
    again = mesh_capture("makehuman", "walk:0.3", n_cameras=7, seed=3, stature=1800.0)
    assert all((again.silhouettes[k] == v).all() for k, v in cap.silhouettes.items())


@needs_cm
def test_mesh_capture_noise_and_yaw():
    clean = mesh_capture("cesiumman", 0.5, n_cameras=4, seed=5, yaw_deg=90.0)
    noisy = mesh_capture("cesiumman", 0.5, n_cameras=4, seed=5, yaw_deg=90.0, noise="realistic")
    assert noisy.true_rig is not noisy.rig and clean.true_rig is clean.rig
    for k, m in clean.silhouettes.items():
        diff = (m ^ noisy.silhouettes[k]).mean()
        assert 0 < diff < 0.05, (k, diff)
    straight = mesh_capture("cesiumman", 0.5, n_cameras=4, seed=5)
    lat = straight.joints["left_hip"] - straight.joints["right_hip"]
    assert np.allclose(_rot_z(90.0) @ lat, clean.joints["left_hip"] - clean.joints["right_hip"])
    with pytest.raises(NotImplementedError):
        mesh_capture("cesiumman", 0.5, noise="hard")  # missing_limb needs body parts


# ----------------------------------------------------------------------- Vlasic


@needs_vl
def test_vlasic_meshes_closed_and_renderable():
    frames = vl.frames()
    assert frames
    V, F, info = vl.load(*frames[0])
    assert info["boundary_edges"] == 0 and 1500 < info["height_mm"] < 2000
    assert 60 < info["volume_l"] < 130 and V[:, 2].min() == 0.0
    cap = mesh_capture("vlasic", f"{frames[0][0]}/{frames[0][1]}", n_cameras=4, seed=1)
    assert cap.joints is None and "segment_lengths" not in cap.truth
    assert all(1000 < m.sum() for m in cap.silhouettes.values())


@needs_mh
def test_plausibility_flags_what_is_outside(mh, dm):
    ch, clip = dm
    V, J, _ = mh.pose_deepmimic(ch, clip("walk").frames[10], 1750.0)
    p = vl.plausibility(J, V, mh.F, 1750.0)
    assert p["all_inside"]
    moved = {k: v + (np.array([0, 0, 250.0]) if "wrist" in k else 0) for k, v in J.items()}
    q = vl.plausibility(moved, V, mh.F, 1750.0)
    assert not q["all_inside"]
    assert {k for k, s in q["inside"].items() if s <= 0.5} == {"left_wrist", "right_wrist"}
