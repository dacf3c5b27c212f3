"""The rigid stage end to end: pinned frames (loose accuracy bounds) and robustness."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hullskel.worker.rigid.skeleton import JOINT_NAMES, RigidError, rigid_skeleton
from hullskel.worker.synthetic.body import posed_body
from hullskel.worker.synthetic.capture import make_capture
from hullskel.worker.synthetic.render import voxelize_body

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
from bench.accuracy import left_right_ok, mpjpe, thinning_polylines  # noqa: E402


@dataclass
class _Hull:
    occupancy: np.ndarray
    origin: np.ndarray
    voxel_size: float
    removed_voxels: int = 0


CHAINS = [
    ("head", "neck", "torso"),
    ("torso", "left_hip", "left_knee", "left_ankle"),
    ("torso", "right_hip", "right_knee", "right_ankle"),
    ("neck", "left_shoulder", "left_elbow", "left_wrist"),
    ("neck", "right_shoulder", "right_elbow", "right_wrist"),
]


def bone_polylines(joints, step=10.0):
    """An ideal curve skeleton: the bones themselves, as world polylines."""
    out = []
    for ch in CHAINS:
        for a, b in zip(ch[:-1], ch[1:], strict=True):
            n = max(int(np.linalg.norm(joints[b] - joints[a]) / step), 1)
            out.append(joints[a] + np.linspace(0, 1, n + 1)[:, None] * (joints[b] - joints[a]))
    return out


def _check(r):
    assert set(r.joints) == set(JOINT_NAMES)
    for v in r.joints.values():
        assert v.shape == (3,) and np.all(np.isfinite(v))
    assert 0.0 <= r.confidence["left_right"] <= 1.0
    assert set(r.confidence["joints"]) == set(JOINT_NAMES)
    assert set(r.segments) == {"spine", "left_leg", "right_leg", "left_arm", "right_arm"}


@pytest.mark.parametrize("pose", ["a_pose", "t_pose", "walk"])
def test_ideal_skeleton_recovers_the_joints(pose):
    body = posed_body(pose)
    occ, origin = voxelize_body(body, 20.0)
    hull = _Hull(occ, origin, 20.0)
    lengths = body.subject.segment_lengths()
    r = rigid_skeleton(
        bone_polylines(body.joints),
        hull,
        np.array([0, 0, 1.0]),
        {"subject": {"segment_lengths": lengths}},
    )
    _check(r)
    e = mpjpe(r.joints, body.joints)
    assert np.mean(list(e.values())) < 60.0
    assert left_right_ok(r.joints, body.joints)


@pytest.mark.parametrize("yaw", [0.0, 150.0, -100.0])
def test_left_right_whichever_way_the_subject_faces(yaw):
    """Walking (knees and elbows bent, feet forward) turned about the vertical."""
    body = posed_body("walk", yaw_deg=yaw)
    occ, origin = voxelize_body(body, 20.0)
    r = rigid_skeleton(bone_polylines(body.joints), _Hull(occ, origin, 20.0), [0, 0, 1.0])
    _check(r)
    assert left_right_ok(r.joints, body.joints)
    assert r.confidence["left_right"] > 0.5


def test_any_up_vector_and_units():
    """A Y-up rig in metres gives the same joints, rotated and scaled."""
    body = posed_body("a_pose")
    occ, origin = voxelize_body(body, 20.0)
    base = rigid_skeleton(bone_polylines(body.joints), _Hull(occ, origin, 20.0), [0, 0, 1.0])
    # world' = R world / 1000 with R: z -> y (Y up), x -> x
    R = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    # The rotated grid: new index (z', y', x') = (-y, z, x).
    occ_r = np.ascontiguousarray(np.transpose(occ, (1, 0, 2))[::-1, :, :])
    ny = occ.shape[1]
    origin_r = (R @ (origin + np.array([0, (ny - 1) * 20.0, 0]))) / 1000.0
    polys = [(R @ p.T).T / 1000.0 for p in bone_polylines(body.joints)]
    r = rigid_skeleton(polys, _Hull(occ_r, origin_r, 0.02), [0, 1.0, 0])
    _check(r)
    for n in JOINT_NAMES:
        assert np.linalg.norm(r.joints[n] * 1000.0 - R @ base.joints[n]) < 25.0, n


@pytest.fixture(scope="module")
def a_pose_96():
    cap = make_capture("a_pose", 7, None, seed=1)
    from hullskel.worker.hull.carve import carve_hull

    return cap, carve_hull(cap.rig, cap.silhouettes, 96)


def test_pinned_a_pose_7_cameras_curve_skeleton(a_pose_96):
    from hullskel.worker.curve.streamlines import curve_skeleton

    cap, hull = a_pose_96
    sk = curve_skeleton(hull.occupancy, hull.origin, hull.voxel_size)
    r = rigid_skeleton(sk.polylines, hull, cap.rig.up, {})
    _check(r)
    e = mpjpe(r.joints, cap.joints)
    assert np.mean(list(e.values())) < 80.0
    assert left_right_ok(r.joints, cap.joints)


@pytest.fixture(scope="module")
def skeleton_at_128():
    """Capture -> hull (resolution 128, as the bench) -> curve skeleton, cached per frame."""
    from hullskel.worker.curve.streamlines import curve_skeleton
    from hullskel.worker.hull.carve import carve_hull

    cache = {}

    def get(pose, n_cameras=7, noise=None, seed=1):
        key = (pose, n_cameras, str(noise), seed)
        if key not in cache:
            cap = make_capture(pose, n_cameras, noise, seed=seed)
            hull = carve_hull(cap.rig, cap.silhouettes, 128)
            sk = curve_skeleton(hull.occupancy, hull.origin, hull.voxel_size)
            cache[key] = (cap, hull, sk.polylines)
        return cache[key]

    return get


ARM_JOINTS = [f"{s}_{j}" for s in ("left", "right") for j in ("shoulder", "elbow", "wrist")]


def test_pinned_stand_arms_close_to_the_body(skeleton_at_128):
    """Arms hanging beside the trunk: the shoulders come from the neck and the chest's
    shoulder line, not from eq. 5 (which put them ~10 cm down the arm: arms ~110 mm)."""
    cap, hull, polylines = skeleton_at_128("stand")
    r = rigid_skeleton(polylines, hull, cap.rig.up, {})
    _check(r)
    e = mpjpe(r.joints, cap.joints)
    assert np.mean(list(e.values())) < 40.0
    assert np.mean([e[n] for n in ARM_JOINTS]) < 45.0
    assert left_right_ok(r.joints, cap.joints)


def test_pinned_left_right_under_calibration_error(skeleton_at_128):
    """0.5 deg / 8 mm calibration error carves the feet away: the knees' bend still tells
    forward from back (the feet alone got this frame mirrored)."""
    cap, hull, polylines = skeleton_at_128("walk", noise={"calibration": [0.5, 8.0]})
    r = rigid_skeleton(polylines, hull, cap.rig.up, {})
    _check(r)
    assert left_right_ok(r.joints, cap.joints)
    assert np.mean(list(mpjpe(r.joints, cap.joints).values())) < 110.0


def test_pinned_t_pose_7_cameras_thinning():
    from hullskel.worker.hull.carve import carve_hull

    cap = make_capture("t_pose", 7, None, seed=1)
    hull = carve_hull(cap.rig, cap.silhouettes, 96)
    pl = thinning_polylines(hull.occupancy, hull.origin, hull.voxel_size)
    r = rigid_skeleton(pl, hull, cap.rig.up, {})
    _check(r)
    assert np.mean(list(mpjpe(r.joints, cap.joints).values())) < 90.0


def test_missing_arm_still_gives_15_joints():
    body = posed_body("a_pose")
    occ, origin = voxelize_body(body, 20.0)
    polys = [
        p
        for p, ch in zip(
            bone_polylines(body.joints), [c for c in CHAINS for _ in c[1:]], strict=True
        )
        if "left_wrist" not in ch
    ]
    r = rigid_skeleton(polys, _Hull(occ, origin, 20.0), [0, 0, 1.0])
    _check(r)
    assert any("arm" in w for w in r.warnings)


def test_failures_name_the_step():
    occ = np.zeros((10, 10, 10), bool)
    with pytest.raises(RigidError) as ei:
        rigid_skeleton([np.zeros((3, 3))], _Hull(occ, np.zeros(3), 1.0), [0, 0, 1.0])
    assert ei.value.step == "torso"
    occ[2:8, 2:8, 2:8] = True
    with pytest.raises(RigidError):
        rigid_skeleton([], _Hull(occ, np.zeros(3), 1.0), [0, 0, 1.0])


@pytest.mark.parametrize("seed", range(8))
def test_junk_skeletons_never_crash(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((30, 20, 20)) < 0.5
    polys = [
        np.cumsum(rng.normal(0, 1.5, (rng.integers(1, 40), 3)), axis=0) + [10, 10, 15]
        for _ in range(rng.integers(1, 12))
    ]
    if seed == 3:
        polys.append(np.full((4, 3), np.nan))
    try:
        r = rigid_skeleton(
            polys, _Hull(occ, np.zeros(3), 1.0), [0, 0, 1.0], {"facing_hint": [0, 1, 0]}
        )
    except RigidError as exc:
        assert exc.step in ("torso", "linking")
    else:
        _check(r)


def _without_bone(joints, a, b):
    return [
        p
        for p, ch in zip(
            bone_polylines(joints),
            [(x, y) for c in CHAINS for x, y in zip(c[:-1], c[1:], strict=True)],
            strict=True,
        )
        if ch != (a, b)
    ]


def test_forearm_missing_from_the_skeleton_continues_the_upper_arm():
    """The skeleton stops at the elbow but the volume holds the (straight) forearm."""
    body = posed_body("a_pose")
    occ, origin = voxelize_body(body, 20.0)
    polys = _without_bone(body.joints, "left_elbow", "left_wrist")
    r = rigid_skeleton(polys, _Hull(occ, origin, 20.0), [0, 0, 1.0])
    _check(r)
    fore = np.linalg.norm(body.joints["left_wrist"] - body.joints["left_elbow"])
    assert np.linalg.norm(r.joints["left_wrist"] - body.joints["left_wrist"]) < 0.3 * fore


def test_forearm_missing_from_skeleton_and_volume_is_hedged():
    """Nothing shows the forearm: the wrist goes part of the way along the upper arm."""
    from hullskel.worker.rigid.skeleton import MISSING_BONE_SHARE, _reach

    path = np.array([[0.0, 0, 0], [0, 0, -100.0], [0, 0, -200.0]])
    p, _, ok = _reach(path, path[-1], 150.0, 2, straight=np.array([0, 0, -1.0]))
    assert not ok and np.allclose(p, [0, 0, -200.0 - MISSING_BONE_SHARE * 150.0])
    p, _, _ = _reach(
        path, path[-1], 150.0, 2, straight=np.array([0, 0, -1.0]), occ_test=lambda a, d, n: 1.0
    )
    assert np.allclose(p, [0, 0, -350.0])
    p, _, _ = _reach(path, path[0], 300.0)  # path ends short: towards its end
    assert np.allclose(p, [0, 0, -300.0])


def test_pinned_stand_with_shadow_and_holes_keeps_the_torso():
    """Regression: a leg path looping up through the pelvis put the torso ~15 cm low."""
    from hullskel.worker.curve.streamlines import curve_skeleton
    from hullskel.worker.params import parse_params
    from hullskel.worker.pipeline import carve_stage

    cap = make_capture("stand", 7, "realistic", seed=1)
    hull = carve_stage(cap.rig, cap.silhouettes, parse_params({}))
    sk = curve_skeleton(hull.occupancy, hull.origin, hull.voxel_size)
    r = rigid_skeleton(sk.polylines, hull, cap.rig.up, {})
    _check(r)
    assert np.linalg.norm(r.joints["torso"] - cap.joints["torso"]) < 70.0
    assert np.mean(list(mpjpe(r.joints, cap.joints).values())) < 90.0


def test_standing_shank_missing_from_the_volume_recovers_the_stature():
    """One view lost the standing shank and foot: the hull's extent is ~ a shank short of
    the stature; the continued shank gives it back (lengths estimated, none given)."""
    body = posed_body("kick")  # the right leg kicks, the left stands
    parts = [p for p in body.parts if p not in ("left_shank", "left_foot")]
    occ, origin = voxelize_body(body.subset(parts), 20.0)
    polys = _without_bone(body.joints, "left_knee", "left_ankle")
    r = rigid_skeleton(polys, _Hull(occ, origin, 20.0), [0, 0, 1.0])
    _check(r)
    H = body.subject.height
    extent = (np.ptp(np.nonzero(occ.any(axis=(1, 2)))[0]) + 1) * 20.0
    assert extent < 0.8 * H  # the premise: the hull alone is far too short
    assert r.height > 0.88 * H
    assert np.linalg.norm(r.joints["left_ankle"] - body.joints["left_ankle"]) < 0.1 * H


def _mesh_frame(family, pose_or_time, **kw):
    """A mesh body (MakeHuman / CesiumMan) through the bench's carve and curve skeleton."""
    from hullskel.worker.curve.streamlines import curve_skeleton
    from hullskel.worker.params import parse_params
    from hullskel.worker.pipeline import carve_stage
    from hullskel.worker.synthetic.meshes import data_available, mesh_capture

    if not data_available(family):
        pytest.skip(f"shared {family} data absent")
    cap = mesh_capture(family, pose_or_time, **kw)
    hull = carve_stage(cap.rig, cap.silhouettes, parse_params({}))
    sk = curve_skeleton(hull.occupancy, hull.origin, hull.voxel_size)
    return cap, hull, sk.polylines


def test_cesiumman_bind_pose_legs_are_legs_and_the_torso_is_low():
    """CesiumMan (stylised: hips at 0.41 H, big head) has its centre of gravity at the
    chest. The first torso point is there, so the second leg had to pass the first leg's
    blocked pelvis and an arm was linked as a leg instead (torso 340 mm high, an ankle
    1 m off); its short legs then overran their skeletons with the sheet's lengths."""
    cap, hull, polylines = _mesh_frame("cesiumman", None, n_cameras=7, seed=1, yaw_deg=10.0)
    r = rigid_skeleton(polylines, hull, cap.rig.up, {})
    _check(r)
    e = mpjpe(r.joints, cap.joints)
    assert not [w for w in r.warnings if "arm" in w or "leg" in w], r.warnings
    assert left_right_ok(r.joints, cap.joints)
    assert e["torso"] < 120.0
    for side in ("left", "right"):
        for j in ("hip", "knee", "ankle"):
            assert e[f"{side}_{j}"] < 100.0, (side, j, e[f"{side}_{j}"])
        assert e[f"{side}_wrist"] < 150.0
    assert e["head"] < 30.0  # measured from the skeleton's end (its head is 0.22 H tall)


def test_standing_leg_is_measured_from_its_own_path():
    """A leg standing on the floor: the ankle is where its path comes down to 0.039 H,
    the knee splits hip-to-ankle as thigh to shank, whatever the sheet's lengths say. A
    path that ends above the floor, or in a shank's section rather than a foot, is not
    measured."""
    from hullskel.worker.rigid.priors import ANKLE_HEIGHT, segment_lengths
    from hullskel.worker.rigid.skeleton import _standing_leg

    H, up = 1500.0, np.array([0.0, 0.0, 1.0])
    hip, knee, ankle = np.array([0, 0, 600.0]), np.array([30, 0, 330.0]), np.array([0, 0, 58.5])
    toe = np.array([160.0, 0, 20.0])
    path = np.concatenate(
        [
            hip + np.linspace(0, 1, 30)[:, None] * (knee - hip),
            knee + np.linspace(0, 1, 30)[1:, None] * (ankle - knee),
            ankle + np.linspace(0, 1, 15)[1:, None] * (toe - ankle),
        ]
    )
    L = segment_lengths(H)  # a 0.49 H leg; this one is 0.36 H

    def foot(c, r):  # a foot 0.15 H long on the floor
        x = np.linspace(-40.0, 190.0, 24)
        return np.column_stack([x, np.zeros_like(x), np.full_like(x, 15.0)])

    got = _standing_leg(path, hip, 0, up, 0.0, H, L, foot)
    assert got is not None
    k, a, _ = got
    assert a[2] == pytest.approx(ANKLE_HEIGHT * H, abs=1.0)
    assert np.linalg.norm(a - ankle) < 30.0
    assert np.linalg.norm(k - knee) < 25.0
    assert _standing_leg(path + [0, 0, 80.0], hip + [0, 0, 80.0], 0, up, 0.0, H, L, foot) is None

    def section(c, r):  # a shank cut off by a view: 0.05 H across
        x = np.linspace(-35.0, 35.0, 8)
        return np.column_stack([x, np.zeros_like(x), np.full_like(x, 15.0)])

    assert _standing_leg(path, hip, 0, up, 0.0, H, L, section) is None


def test_real_capture_lateral_line_from_chest_and_upper_arms():
    """Pose2Sim's 4-camera hull (a real person on one leg, the right arm raised): the
    chest's section follows the cameras, so the chest alone mirrored this frame and put
    the shoulders ~250 mm off; the upper arms' line averaged in gets left and right."""
    import json

    from hullskel.worker.hull.camera import parse_rig
    from hullskel.worker.io.silhouettes import decode_silhouettes
    from hullskel.worker.pipeline import run_frame

    root = Path(__file__).resolve().parents[3].parent / "shared" / "data"
    data = root / "pose2sim_demo_singleperson" / "silhouettes_mediapipe"
    if not (data / "f045").is_dir():
        pytest.skip("shared Pose2Sim demo absent")
    rig = parse_rig(json.loads((data / "rig.json").read_text()))
    ref = json.loads((data / "reference_mediapipe_triangulated.json").read_text())["f045"]
    pngs = {c.name: (data / "f045" / f"{c.name}.png").read_bytes() for c in rig.cameras}
    res = run_frame(rig, decode_silhouettes(rig, pngs), {"fit": False})
    pairs = [(f"left_{j}", f"right_{j}") for j in ("hip", "knee", "ankle", "wrist")]

    def dist(a, b):
        return float(np.linalg.norm(np.asarray(res["joints"][a]) - np.asarray(ref[b])))

    same = np.mean([dist(a, a) + dist(b, b) for a, b in pairs]) / 2
    swap = np.mean([dist(a, b) + dist(b, a) for a, b in pairs]) / 2
    assert same < 0.5 * swap, (same, swap)
    assert same < 150.0


@pytest.mark.parametrize("up", [[0, 1.0, 0], [1.0, 0, 0], [0, 0, -1.0]])
def test_a_body_that_is_not_upright_is_labelled_from_its_shape(up):
    """An upright body seen by a rig whose up is not the body's (lying on its back, on its
    side, upside down): the trunk's own axis replaces up, the head is the thick tip, the
    legs the chains farthest from it. The old rule (legs = the lowest chains along up, head
    = the highest) took an arm or the head for a leg here (MPJPE 360-850 mm)."""
    body = posed_body("walk")
    occ, origin = voxelize_body(body, 20.0)
    r = rigid_skeleton(
        bone_polylines(body.joints),
        _Hull(occ, origin, 20.0),
        np.array(up),
        {"subject": {"segment_lengths": body.subject.segment_lengths()}},
    )
    _check(r)
    e = mpjpe(r.joints, body.joints)
    assert np.mean(list(e.values())) < 60.0, e
    assert max(e.values()) < 150.0, e
    assert left_right_ok(r.joints, body.joints)
    assert any("not upright" in w for w in r.warnings), r.warnings


def test_upright_body_keeps_the_rigs_up():
    """The same body and skeleton with the rig's up along the body: no change of frame."""
    body = posed_body("walk")
    occ, origin = voxelize_body(body, 20.0)
    r = rigid_skeleton(bone_polylines(body.joints), _Hull(occ, origin, 20.0), [0, 0, 1.0])
    assert not any("not upright" in w for w in r.warnings), r.warnings


def _clip_frame(clip, k=0.5):
    from hullskel.worker.synthetic.mocap import clip_frames

    try:
        fr = clip_frames(clip, "deepmimic")
    except FileNotFoundError:
        pytest.skip(f"DeepMimic clip {clip!r} absent")
    return fr[int(k * (len(fr) - 1))]


@pytest.mark.parametrize("clip", ["crawl", "cartwheel"])
def test_pinned_crawl_and_cartwheel_curve_skeleton(clip, skeleton_at_128):
    """Bench dev frames (7 clean views, curve skeleton at 128): crawling on the floor (the
    volume is 0.3 statures tall, which the old stage took for the stature) and a cartwheel
    (hands on the floor, feet in the air: the arms were taken for legs). Old: 526 mm and
    1007 mm MPJPE; now 78 and 40 mm, left/right right, the stature within 10 %."""
    cap, hull, polylines = skeleton_at_128(_clip_frame(clip), 7, None, 4)
    r = rigid_skeleton(polylines, hull, cap.rig.up, {})
    _check(r)
    e = mpjpe(r.joints, cap.joints)
    assert np.mean(list(e.values())) < 110.0, e
    assert e["head"] < 60.0 and e["torso"] < 100.0
    assert left_right_ok(r.joints, cap.joints)
    H = cap.truth["segment_lengths"]["hip_knee"] / 0.245
    assert abs(r.height / H - 1.0) < 0.12, (r.height, H)


def test_a_folded_knee_is_found_at_the_fold():
    """A kneeling leg: thigh 400 mm forward, shank ~400 mm back under it. With a thigh
    length longer than the path shows (its corner rounded off, or a given length), no
    path point is 430 mm from the hip, so plain stepping runs to the foot (crawl frames
    with the true lengths: knees 470 mm off); the fold is the knee."""
    from hullskel.worker.rigid.skeleton import _step_folded, step_along

    hip = np.zeros(3)
    thigh = np.linspace([0.0, 0, 0], [400.0, 0, 0], 41)
    shank = np.linspace([400.0, 0, 0], [60.0, 0, -200.0], 41)[1:]
    path = np.concatenate([thigh, shank])
    plain, _, ok = step_along(path, hip, 430.0)
    assert not ok and np.linalg.norm(plain - path[-1]) < 1e-9  # the premise: the foot
    knee, k, ok = _step_folded(path, hip, 430.0)
    assert ok and np.linalg.norm(knee - [400.0, 0, 0]) < 1e-6
    assert k == 39  # the ankle is stepped for from the knee on
    # an extended leg: the first point at the length, as step_along
    straight = np.linspace([0.0, 0, 0], [0.0, 0, -900.0], 91)
    assert np.allclose(_step_folded(straight, hip, 430.0)[0], [0, 0, -430.0])


def test_voxel_mean_is_numpys():
    from hullskel.worker.rigid.skeleton import _mean_rows

    rng = np.random.default_rng(41)
    for n in (1, 2, 7, 1000, 50000):
        xyz = rng.integers(0, 300, (n, 3)).astype(np.float64)
        assert np.array_equal(_mean_rows(xyz), xyz.mean(axis=0))


def test_a_skeleton_that_lost_its_limbs_says_to_raise_the_resolution():
    """Arms up on a tall random subject at resolution 64 (35 mm voxels): the limbs are two
    or three voxels thick and leave no curve, so no leg links. The error says why and what
    to try, instead of only "no leg"."""
    from hullskel.worker.params import PipelineError
    from hullskel.worker.pipeline import run_frame

    cap = make_capture("arms_up", n_cameras=7, seed=2168, subject="random")
    try:
        run_frame(cap.rig, cap.silhouettes, {"resolution": 64, "fit": False})
    except PipelineError as exc:
        assert exc.step == "rigid.linking"
        assert "1 piece(s) and no limbs" in exc.detail and "params.resolution" in exc.detail
    else:
        pytest.skip("this frame no longer loses its limbs at resolution 64")
    # at the default resolution the same frame has its limbs
    res = run_frame(cap.rig, cap.silhouettes, {"fit": False})
    assert set(res["joints"]) == set(JOINT_NAMES)
