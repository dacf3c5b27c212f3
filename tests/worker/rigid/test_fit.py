"""The body fit (hullskel.worker.rigid.fit): energy, Jacobian, recovery, hypotheses, wiring."""

from __future__ import annotations

import numpy as np
import pytest
from hullskel.worker.joint_set import JOINT_NAMES, segment_lengths_of
from hullskel.worker.params import InputError, parse_params
from hullskel.worker.rigid.fit import fit_body
from hullskel.worker.rigid.fit.energy import make_views, render_mask, residuals
from hullskel.worker.rigid.fit.model import (
    JI,
    LENGTH_PARAMS,
    N_PARAMS,
    N_PARAMS_FREE,
    BodyModel,
    limb_slice,
)
from hullskel.worker.rigid.fit.solve import FD_STEP, FD_STEP_FREE, _costs, jacobian
from hullskel.worker.synthetic.capture import make_capture


def _mpjpe(a: dict, b: dict) -> float:
    return float(
        np.mean([np.linalg.norm(np.asarray(a[n]) - np.asarray(b[n])) for n in JOINT_NAMES])
    )


def _left_right_ok(pred: dict, truth: dict) -> bool:
    same = swapped = 0.0
    for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"):
        a, b = f"left_{j}", f"right_{j}"
        same += np.linalg.norm(pred[a] - truth[a]) + np.linalg.norm(pred[b] - truth[b])
        swapped += np.linalg.norm(pred[a] - truth[b]) + np.linalg.norm(pred[b] - truth[a])
    return bool(same <= swapped)


@pytest.fixture(scope="module")
def walk():
    return make_capture("walk", n_cameras=7, seed=3)


@pytest.fixture(scope="module")
def capsule_world(walk):
    """The fit's own capsule body at the walk's true joints, rendered into the walk's rig."""
    model = BodyModel(walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up)
    sils = {c.name: render_mask(model, np.zeros(N_PARAMS), c) for c in walk.rig.cameras}
    return model, sils


def test_energy_is_near_zero_at_the_true_pose_and_grows_when_a_limb_moves(walk, capsule_world):
    model, sils = capsule_world
    views = make_views(walk.rig, sils, 0.5)
    R, n_img = residuals(model, views, np.zeros((1, N_PARAMS)))
    img = np.abs(R[0, :n_img])
    assert np.mean(img) < 0.6  # px, full resolution: the pixel grid's own rounding
    assert np.percentile(img, 95) < 2.0
    base = float(_costs(R, n_img)[0])
    moved = np.zeros((3, N_PARAMS))
    moved[0, limb_slice(2).start] = 0.4  # left upper arm swung 0.4 rad
    moved[1, limb_slice(0).start + 2] = 0.4  # left shank
    moved[2, 0] = 30.0  # whole body 30/1000 statures sideways
    Rm, _ = residuals(model, views, moved)
    costs = _costs(Rm, n_img)
    assert np.all(costs > 20.0 * max(base, 1.0)), (base, costs)


@pytest.mark.parametrize("n_params", [N_PARAMS, N_PARAMS_FREE])
def test_batched_jacobian_matches_a_naive_one_parameter_at_a_time_twin(walk, n_params):
    model = BodyModel(walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up)
    views = make_views(walk.rig, walk.silhouettes, 0.25)
    rng = np.random.default_rng(0)
    theta = rng.normal(0.0, 0.05, n_params)
    theta[:3] = rng.normal(0.0, 5.0, 3)
    step = FD_STEP if n_params == N_PARAMS else FD_STEP_FREE
    J = jacobian(model, views, theta)
    r0 = residuals(model, views, theta[None])[0][0]
    naive = np.empty_like(J)
    for k in range(n_params):  # plain Python, one call per parameter
        t = theta.copy()
        t[k] += step[k]
        naive[:, k] = (residuals(model, views, t[None])[0][0] - r0) / step[k]
    np.testing.assert_allclose(J, naive, rtol=1e-6, atol=1e-6)
    assert np.count_nonzero(np.abs(J).sum(axis=0)) == n_params  # every parameter is seen


def test_fit_from_a_perturbed_start_recovers_the_true_pose(walk):
    truth = walk.joints
    L = segment_lengths_of(truth)
    model = BodyModel(truth, L, 1750.0, walk.rig.up)
    rng = np.random.default_rng(1)
    theta = rng.normal(0.0, 0.12, N_PARAMS)
    theta[:3] = rng.normal(0.0, 15.0, 3)  # ~25 mm
    start = model.joints_dict(theta)
    before = _mpjpe(start, truth)
    f = fit_body(walk.rig, walk.silhouettes, start, 1750.0, None, L, walk.rig.up)
    after = _mpjpe(f.joints, truth)
    assert before > 40.0
    assert after < 20.0 and after < 0.4 * before, (before, after)
    assert set(f.joints) == set(JOINT_NAMES)
    assert f.iterations > 0 and f.energy >= 0.0 and f.ms > 0.0
    assert 0.0 <= f.confidence["left_right"] <= 1.0
    assert all(0.0 <= c <= 1.0 for c in f.confidence["joints"].values())


def test_a_left_right_swapped_start_gets_fixed(walk):
    truth = walk.joints
    swapped = dict(truth)
    for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"):
        swapped[f"left_{j}"], swapped[f"right_{j}"] = truth[f"right_{j}"], truth[f"left_{j}"]
    assert not _left_right_ok(swapped, truth)
    L = segment_lengths_of(truth)
    f = fit_body(walk.rig, walk.silhouettes, swapped, 1750.0, None, L, walk.rig.up)
    assert f.hypothesis != "rigid"
    assert _left_right_ok(f.joints, truth)
    assert _mpjpe(f.joints, truth) < 25.0


@pytest.mark.parametrize(
    ("pose", "wrong"), [("stand", "forward"), ("arms_up", "down"), ("arms_up", "forward")]
)
def test_arms_started_wrong_are_re_seeded_hanging_and_raised(monkeypatch, pose, wrong):
    """Arms the rigid stage sent the wrong way (merged with the trunk in the hull, a
    chain run off into a phantom): from there the fit alone keeps them wrong (> 100 mm);
    each arm re-seeded hanging and raised (``solve._reseed_limbs``) lands where the
    silhouettes have it."""
    from hullskel.worker.rigid.fit import solve

    cap = make_capture(pose, n_cameras=7, seed=3)
    T = {n: np.asarray(v, float) for n, v in cap.joints.items()}
    L = segment_lengths_of(T)
    up = np.asarray(cap.rig.up, float)
    fwd = np.cross(T["left_hip"] - T["right_hip"], up)
    d = fwd / np.linalg.norm(fwd) if wrong == "forward" else -up
    start = dict(T)
    for s in ("left", "right"):
        start[f"{s}_elbow"] = T[f"{s}_shoulder"] + L["shoulder_elbow"] * d
        start[f"{s}_wrist"] = start[f"{s}_elbow"] + L["elbow_wrist"] * d
    assert _mpjpe(start, T) > 150.0
    f = fit_body(cap.rig, cap.silhouettes, start, 1750.0, None, L, up)
    assert _mpjpe(f.joints, T) < 20.0
    want = "hanging" if pose == "stand" else "raised"
    assert f.reseeded == {"left_arm": want, "right_arm": want}, f.reseeded
    monkeypatch.setattr(solve, "RESEED_ITERS", 0)
    without = fit_body(cap.rig, cap.silhouettes, start, 1750.0, None, L, up)
    assert _mpjpe(without.joints, T) > 100.0  # the re-seeds this test is about are needed


def test_an_elbow_bent_the_wrong_way_is_flipped(monkeypatch):
    """The dev split's punch at 0.7 (DeepMimic, 7 cameras): the fit bends the left elbow
    up where it hangs down, the wrist near its place (elbow 356 mm off); the re-seed with
    that elbow turned half a turn about the shoulder-wrist line (``solve._elbow_flipped``)
    takes it back."""
    from hullskel.worker.pipeline import run_frame
    from hullskel.worker.rigid.fit import solve
    from hullskel.worker.synthetic.mocap import clip_frames

    try:
        fr = clip_frames("punch", "deepmimic")
    except FileNotFoundError:
        pytest.skip("DeepMimic clip 'punch' absent")
    cap = make_capture(fr[int(0.7 * (len(fr) - 1))], n_cameras=7, seed=3)

    def run() -> tuple[float, dict]:
        r = run_frame(cap.rig, cap.silhouettes, {})
        d = np.linalg.norm(np.asarray(r["joints"]["left_elbow"]) - cap.joints["left_elbow"])
        return float(d), r["fit"]["reseeded"]

    mm, reseeded = run()
    assert mm < 40.0 and reseeded.get("left_arm") == "flipped", (mm, reseeded)
    monkeypatch.setattr(solve, "FLIP_SEEDS", False)
    mm, reseeded = run()
    assert mm > 200.0 and "flipped" not in reseeded.values()  # the flip is what this is about


def test_the_flipped_seed_keeps_the_limb_end_and_mirrors_its_middle_joint(walk):
    """``solve._elbow_flipped`` on the posed model: the wrist (ankle) stays, the elbow (knee)
    lands at its mirror image through the root-to-end line, nothing else moves; a straight
    limb gets no such seed."""
    from hullskel.worker.rigid.fit.model import LIMBS
    from hullskel.worker.rigid.fit.solve import _elbow_flipped

    model = BodyModel(walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up)
    rng = np.random.default_rng(5)
    theta = rng.normal(0.0, 0.2, N_PARAMS)
    for k, (_name, j1, j2, j3, _parent) in enumerate(LIMBS):
        th = theta.copy()
        th[limb_slice(k).start + 2] = 0.9  # bend the distal bone well
        J = model.pose(th[None]).joints[0]
        f = _elbow_flipped(model, th, k)
        assert f is not None
        J2 = model.pose(f[None]).joints[0]
        a, e, w = J[JI[j1]], J[JI[j2]], J[JI[j3]]
        np.testing.assert_allclose(J2[JI[j3]], w, atol=1e-6)
        axis = (w - a) / np.linalg.norm(w - a)
        np.testing.assert_allclose(J2[JI[j2]], a + 2 * ((e - a) @ axis) * axis - (e - a), atol=1e-6)
        moved = {JI[j2], JI[j3]}
        np.testing.assert_allclose(np.delete(J2, list(moved), 0), np.delete(J, list(moved), 0))
        straight = theta.copy()
        d = (w - a) / np.linalg.norm(w - a)
        straight[limb_slice(k)] = model.limb_params_for(theta, k, d, d)
        assert _elbow_flipped(model, straight, k) is None


def test_limb_params_for_points_the_bones_along_the_given_directions(walk):
    """``BodyModel.limb_params_for`` against the posed model itself: at a random pose,
    each limb's parameters for two random directions give bones along them, and the
    re-seeds' hanging arm points down, a little out from the side."""
    from hullskel.worker.rigid.fit.model import LIMBS
    from hullskel.worker.rigid.fit.solve import HANG_OUT, _hanging_params

    model = BodyModel(walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up)
    rng = np.random.default_rng(2)
    theta = rng.normal(0.0, 0.3, N_PARAMS)
    for k, (name, *_) in enumerate(LIMBS):
        t1, t2 = rng.normal(size=(2, 3))
        t1, t2 = t1 / np.linalg.norm(t1), t2 / np.linalg.norm(t2)
        th = theta.copy()
        th[limb_slice(k)] = model.limb_params_for(theta, k, t1, t2)
        u1, u2 = model.pose(th[None]).dirs[name]
        np.testing.assert_allclose(u1[0], t1, atol=1e-9)
        np.testing.assert_allclose(u2[0], t2, atol=1e-9)
        # only that limb moved
        others = [i for i in range(N_PARAMS) if i not in range(*limb_slice(k).indices(N_PARAMS))]
        np.testing.assert_array_equal(th[others], theta[others])
    up = np.asarray(walk.rig.up, float)
    for k in (2, 3):
        th = theta.copy()
        th[limb_slice(k)] = _hanging_params(model, theta, k, up)
        pose = model.pose(th[None])
        u1, u2 = pose.dirs[LIMBS[k][0]]
        np.testing.assert_allclose(u1, u2, atol=1e-9)  # straight
        assert np.degrees(np.arccos(-u1[0] @ up)) == pytest.approx(np.degrees(HANG_OUT), abs=0.5)
        J = pose.joints[0]
        side = J[JI[LIMBS[k][1]]] - J[JI["neck"]]
        assert (u1[0] @ (side - (side @ up) * up)) > 0.0  # out from the trunk's side


def test_params_fit_is_checked():
    assert parse_params({}).fit is True
    assert parse_params({"fit": False}).fit is False
    assert parse_params({"fit": False}).to_dict()["fit"] is False
    assert "fit" not in parse_params({"fit": False}).extra
    for bad in ("yes", 1, 0, [True]):
        with pytest.raises(InputError) as exc:
            parse_params({"fit": bad})
        assert exc.value.loc == ["params", "fit"]


def test_pipeline_runs_the_fit_by_default_and_fit_false_gives_the_rigid_answer():
    from hullskel.worker.io.capture import sample_capture
    from hullskel.worker.pipeline import run_frame

    rig, sils, _ = sample_capture()
    seen = []
    on = run_frame(rig, sils, {"resolution": 48}, progress=lambda s, f: seen.append(s))
    off = run_frame(rig, sils, {"resolution": 48, "fit": False})
    assert "fit" in seen and seen.index("fit") > seen.index("rigid")
    assert set(on["fit"]) == {
        "hypothesis", "energy", "iterations", "ms", "lengths", "keypoints", "reseeded"
    }  # fmt: skip
    assert isinstance(on["fit"]["reseeded"], dict)
    assert on["fit"]["keypoints"] == 0  # no params.keypoints
    assert set(on["fit"]["lengths"]) == set(LENGTH_PARAMS)
    assert on["timings_ms"]["fit"] > 0
    assert "fit" not in off and "fit" not in off["timings_ms"]
    assert set(on["joints"]) == set(off["joints"]) == set(JOINT_NAMES)
    assert on["curve_skeleton"] == off["curve_skeleton"]


def test_the_compiled_image_residuals_match_their_numpy_twin(walk):
    from hullskel.worker.rigid.fit.energy import image_residuals, image_residuals_numpy

    model = BodyModel(walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up)
    rng = np.random.default_rng(2)
    theta = rng.normal(0.0, 0.2, (3, N_PARAMS))
    pose = model.pose(theta)
    for scale in (0.25, 0.5):
        views = make_views(walk.rig, walk.silhouettes, scale)
        a, na = image_residuals(model, views, pose)
        b, nb = image_residuals_numpy(model, views, pose)
        assert na == nb
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-6)


def test_hands_above_the_head_are_fitted_from_the_arms_up_hypothesis():
    """The rigid stage takes the head from a raised arm (and the stature from the hands'
    height); the arms-up starts, at smaller statures, explain the silhouettes."""
    from hullskel.worker.pipeline import run_frame

    cap = make_capture("arms_up", n_cameras=7, seed=1)
    off = run_frame(cap.rig, cap.silhouettes, {"fit": False})
    on = run_frame(cap.rig, cap.silhouettes, {})
    rigid_err = _mpjpe({k: np.asarray(v) for k, v in off["joints"].items()}, cap.joints)
    fit_err = _mpjpe({k: np.asarray(v) for k, v in on["joints"].items()}, cap.joints)
    assert on["fit"]["hypothesis"].startswith("arms_up")
    assert fit_err < 30.0 and fit_err < 0.3 * rigid_err, (rigid_err, fit_err)


def _central_jacobian(model, views, theta, h):
    T = np.vstack([theta + np.diag(h), theta - np.diag(h)])
    R, _ = residuals(model, views, T)
    n = len(theta)
    return ((R[:n] - R[n:]) / (2.0 * h)[:, None]).T


@pytest.mark.parametrize(
    ("distortion", "n_params"),
    [(False, N_PARAMS), (True, N_PARAMS), (False, N_PARAMS_FREE), (True, N_PARAMS_FREE)],
)
def test_the_analytic_jacobian_matches_finite_differences_off_the_seams(distortion, n_params):
    """Analytic vs central differences at random poses, both pyramid levels, with and
    without lens distortion. Seams (a bilinear cell boundary, the silhouette edge, the
    nearest capsule switching, an axis-end clamp, the coverage clip) are found as the rows
    whose central differences at two steps disagree: those residuals are not smooth within
    the step, and are left out (they must stay few). With free lengths (35 parameters)
    the eight relative length changes are random too, and the length priors' rows
    (a pull and a bound hinge, here violated on one segment) are compared as well."""
    from hullskel.worker.rigid.fit.jacobian import residuals_and_jacobian

    cap = make_capture("walk", n_cameras=7, seed=3, distortion=distortion)
    model = BodyModel(cap.joints, segment_lengths_of(cap.joints), 1750.0, cap.rig.up)
    rng = np.random.default_rng(5)
    h = np.r_[np.full(3, 1e-2), np.full(n_params - 3, 1e-5)]
    for scale in (0.25, 0.5):
        views = make_views(cap.rig, cap.silhouettes, scale)
        for _ in range(2):
            theta = rng.normal(0.0, 0.15, n_params)
            theta[:3] = rng.normal(0.0, 10.0, 3)
            if n_params == N_PARAMS_FREE:
                theta[N_PARAMS:] = rng.uniform(-0.2, 0.2, n_params - N_PARAMS)
                theta[-1] = 0.45  # beyond the bound: its hinge is live
            r, J, n_img = residuals_and_jacobian(model, views, theta)
            R0, n0 = residuals(model, views, theta[None])
            assert n_img == n0
            np.testing.assert_allclose(r, R0[0], rtol=0, atol=1e-9)
            J1 = _central_jacobian(model, views, theta, h)
            J2 = _central_jacobian(model, views, theta, 0.5 * h)
            size = np.abs(J1).max(axis=1) + 1e-3
            smooth = np.abs(J1 - J2).max(axis=1) / size < 1e-4
            assert smooth.mean() > 0.97, smooth.mean()
            rel = np.abs(J - J2).max(axis=1)[smooth] / size[smooth]
            assert np.max(rel) < 1e-3, np.max(rel)
            assert np.count_nonzero(np.abs(J[:n_img]).sum(axis=0)) == n_params


def test_the_compiled_kinematics_match_their_numpy_twin(walk):
    model = BodyModel(
        walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up,
        np.linspace(0.8, 1.2, 22),
    )  # fmt: skip
    rng = np.random.default_rng(4)
    for n_params in (N_PARAMS, N_PARAMS_FREE):
        theta = rng.normal(0.0, 0.4, (16, n_params))
        theta[:, :3] *= 50.0
        theta[:, N_PARAMS:] *= 0.5  # relative length changes within +-0.6
        theta[0] = 0.0
        a, b = model.pose_numpy(theta), model.pose(theta)
        for f in ("joints", "a", "b", "left_p", "fwd_p", "up_p", "up_c", "twist"):
            np.testing.assert_allclose(
                getattr(b, f), getattr(a, f), rtol=0, atol=1e-9, err_msg=f"{f} ({n_params})"
            )
        assert set(a.dirs) == set(b.dirs)
        for k in a.dirs:
            for x, y in zip(a.dirs[k], b.dirs[k], strict=True):
                np.testing.assert_allclose(y, x, rtol=0, atol=1e-12)
    # zero length changes are the fixed-length pose; the lengths are those of the joints
    th = rng.normal(0.0, 0.3, N_PARAMS)
    free = np.r_[th, np.zeros(N_PARAMS_FREE - N_PARAMS)]
    np.testing.assert_allclose(model.pose(free).joints, model.pose(th).joints, atol=1e-12)
    s = np.linspace(-0.3, 0.3, N_PARAMS_FREE - N_PARAMS)
    got = segment_lengths_of(model.joints_dict(np.r_[th, s]))
    want = model.lengths_at(np.r_[th, s])
    for i, name in enumerate(LENGTH_PARAMS):
        assert want[name] == pytest.approx(model.lengths[name] * (1 + s[i]), rel=1e-12)
        assert got[name] == pytest.approx(want[name], rel=1e-9), name
    with pytest.raises(ValueError):
        model.pose(np.zeros((1, N_PARAMS + 1)))


def test_analytic_and_finite_difference_fits_agree(walk):
    truth = walk.joints
    L = segment_lengths_of(truth)
    model = BodyModel(truth, L, 1750.0, walk.rig.up)
    rng = np.random.default_rng(7)
    theta = rng.normal(0.0, 0.1, N_PARAMS)
    theta[:3] = rng.normal(0.0, 10.0, 3)
    start = model.joints_dict(theta)
    fits = {
        m: fit_body(walk.rig, walk.silhouettes, start, 1750.0, None, L, walk.rig.up, jacobian=m)
        for m in ("fd", "analytic")
    }
    assert fits["fd"].hypothesis == fits["analytic"].hypothesis
    assert abs(_mpjpe(fits["fd"].joints, truth) - _mpjpe(fits["analytic"].joints, truth)) < 3.0
    # the solve stops after a few iterations, not at a tight optimum: the two Jacobians
    # (a tangent, a 1e-3 rad secant) end a few mm apart, equally far from the truth
    assert _mpjpe(fits["fd"].joints, fits["analytic"].joints) < 8.0
    with pytest.raises(ValueError):
        fit_body(walk.rig, walk.silhouettes, start, 1750.0, None, L, walk.rig.up, jacobian="x")


def test_pruning_far_behind_hypotheses_leaves_the_answer(walk):
    truth = walk.joints
    swapped = dict(truth)
    for j in ("shoulder", "elbow", "wrist"):
        swapped[f"left_{j}"], swapped[f"right_{j}"] = truth[f"right_{j}"], truth[f"left_{j}"]
    L = segment_lengths_of(truth)
    a, b = (
        fit_body(walk.rig, walk.silhouettes, swapped, 1750.0, None, L, walk.rig.up, prune=p)
        for p in (False, True)
    )
    assert a.hypothesis == b.hypothesis
    for n in JOINT_NAMES:
        np.testing.assert_allclose(a.joints[n], b.joints[n], rtol=0, atol=1e-9)
    assert b.iterations <= a.iterations


def test_the_inner_distance_transform_from_the_crop_is_the_whole_images(walk):
    import cv2

    for scale in (0.25, 0.5):
        views = make_views(walk.rig, walk.silhouettes, scale)
        for v, cam in zip(views, walk.rig.cameras, strict=True):
            m = np.asarray(walk.silhouettes[cam.name], dtype=bool)
            if scale != 1.0:
                size = (int(round(m.shape[1] * scale)), int(round(m.shape[0] * scale)))
                m = cv2.resize(m.astype(np.uint8) * 255, size, interpolation=cv2.INTER_AREA) > 127
            full = cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            np.testing.assert_allclose(v.dt_in, full, rtol=0, atol=1e-4)


def test_an_extra_start_at_the_truth_wins_over_a_bad_rigid_start(walk):
    """``extra_starts`` (e.g. a take's previous frame) is one more hypothesis: from far off
    starts the labelling hypotheses end in a worse minimum; the true pose wins."""
    truth = walk.joints
    L = segment_lengths_of(truth)
    model = BodyModel(truth, L, 1750.0, walk.rig.up)
    theta = np.zeros(N_PARAMS)
    for k in range(4):  # every limb swung far off, beyond what a few iterations undo
        theta[limb_slice(k)] = [0.9, -0.6, 0.8, 0.5]
    theta[:3] = [60.0, -40.0, 0.0]
    bad = model.joints_dict(theta)
    plain = fit_body(walk.rig, walk.silhouettes, bad, 1750.0, None, L, walk.rig.up)
    f = fit_body(
        walk.rig, walk.silhouettes, bad, 1750.0, None, L, walk.rig.up,
        extra_starts={"previous": truth},
    )  # fmt: skip
    assert f.hypothesis == "extra:previous", f.hypothesis
    assert "extra:previous" in f.energies
    assert _mpjpe(f.joints, truth) < 15.0  # the capsule body against the generator's
    assert _mpjpe(plain.joints, truth) > 2.0 * _mpjpe(f.joints, truth)
    with pytest.raises(ValueError):
        fit_body(
            walk.rig, walk.silhouettes, bad, 1750.0, None, L, walk.rig.up,
            extra_starts={"short": {"torso": truth["torso"]}},
        )  # fmt: skip


def test_free_lengths_are_measured_from_the_silhouettes(walk, capsule_world):
    """The fit's own capsule body rendered with the walk's lengths, fitted from priors that
    are 10-12 % off on the limbs (as the anthropometric ratios are on bodies we did not
    design; each limb's two bones alike, as the prior holds their split): with
    ``free_lengths`` the fitted lengths come near the truth and so do the joints;
    without, the given lengths stand."""
    model, sils = capsule_world
    truth = walk.joints
    L = segment_lengths_of(truth)
    off = {"hip_knee": 1.1, "knee_ankle": 1.1, "shoulder_elbow": 0.88, "elbow_wrist": 0.88}
    prior = {k: v * off.get(k, 1.0) for k, v in L.items()}
    fits = {
        free: fit_body(walk.rig, sils, truth, 1750.0, None, prior, walk.rig.up, free_lengths=free)
        for free in (False, True)
    }
    for k in off:  # every wrong limb length moves toward the truth
        before = abs(prior[k] / L[k] - 1.0)
        after = abs(fits[True].lengths[k] / L[k] - 1.0)
        assert after < 0.5 * before, (k, before, after)
    assert fits[False].lengths == pytest.approx(prior, rel=1e-12)
    e_fixed, e_free = (_mpjpe(fits[f].joints, truth) for f in (False, True))
    assert e_free < 20.0 and e_free < 0.6 * e_fixed, (e_fixed, e_free)
    measured = segment_lengths_of(fits[True].joints)
    for k, v in fits[True].lengths.items():
        assert measured[k] == pytest.approx(v, rel=1e-6), k


def test_the_compiled_priors_match_their_numpy_twin(walk):
    from hullskel.worker.rigid.fit.energy import prior_residuals, prior_residuals_numpy

    model = BodyModel(walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up)
    rng = np.random.default_rng(6)
    for n_params in (N_PARAMS, N_PARAMS_FREE):
        theta = rng.normal(0.0, 0.8, (32, n_params))  # far enough to violate every limit
        theta[:, N_PARAMS:] *= 0.6
        pose = model.pose(theta)
        a, b = prior_residuals(model, theta, pose), prior_residuals_numpy(model, theta, pose)
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
        assert np.all(np.count_nonzero(b, axis=0) > 0)  # every prior row is live somewhere


def test_the_pipeline_fits_lengths_unless_the_subject_gives_them():
    """``fit_stage``: free lengths without ``params.subject.segment_lengths`` (the summary
    holds the fitted ones), the given ones held with them."""
    from hullskel.worker.io.capture import sample_capture
    from hullskel.worker.pipeline import run_frame
    from hullskel.worker.rigid.joints import LENGTH_RATIOS

    rig, sils, _ = sample_capture()
    free = run_frame(rig, sils, {"resolution": 48})
    given = {k: round(v * 1.05, 1) for k, v in free["fit"]["lengths"].items()}
    held = run_frame(rig, sils, {"resolution": 48, "subject": {"segment_lengths": given}})
    assert held["fit"]["lengths"] == pytest.approx(given, rel=1e-4)
    measured = segment_lengths_of({k: np.asarray(v) for k, v in held["joints"].items()})
    assert measured == pytest.approx(given, rel=1e-4)
    # free: the lengths of the fitted joints, no longer all one stature's priors
    per_h = [free["fit"]["lengths"][k] / LENGTH_RATIOS[k] for k in LENGTH_PARAMS]
    assert max(per_h) > 1.01 * min(per_h), per_h
    measured = segment_lengths_of({k: np.asarray(v) for k, v in free["joints"].items()})
    assert measured == pytest.approx(free["fit"]["lengths"], rel=1e-3)


# --------------------------------------------------------------------------- fast kernels
# (#14: each fast path of the fit held equal to its slow twin)


@pytest.mark.parametrize("n_params", [N_PARAMS, N_PARAMS_FREE])
def test_the_fused_normal_equations_match_those_of_the_materialised_jacobian(walk, n_params):
    """``normal_equations`` (the Jacobian's rows added to J^T W J as they are made, all
    views in one call) against ``solve._normal_equations`` of ``residuals_and_jacobian``'s
    Jacobian with ``solve._robust``'s weights, per-view kernels and all views packed:
    every image row Huber, and ``E_cover``'s rows Cauchy (the solver's losses)."""
    from hullskel.worker.rigid.fit.energy import n_outline
    from hullskel.worker.rigid.fit.jacobian import normal_equations, residuals_and_jacobian
    from hullskel.worker.rigid.fit.solve import (
        COVER_CAUCHY_PX,
        HUBER_PX,
        _normal_equations,
        _robust,
    )

    model = BodyModel(walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up)
    rng = np.random.default_rng(7)
    for scale in (0.25, 0.5):
        views = make_views(walk.rig, walk.silhouettes, scale)
        assert views.packed is not None
        for _ in range(2):
            theta = rng.normal(0.0, 0.15, n_params)
            theta[:3] = rng.normal(0.0, 20.0, 3)
            r, J, n_img = residuals_and_jacobian(model, list(views), theta)
            n_out = n_outline(views, model)
            assert 0 < n_out < n_img
            for cover, split in ((0.0, None), (COVER_CAUCHY_PX, n_out)):
                _, w = _robust(r, n_img, split)
                assert np.any(w < 1.0)  # some residuals beyond the Huber threshold
                A, g = _normal_equations(np.ascontiguousarray(J), w, r)
                for vs in (views, list(views)):  # packed, and one kernel call per view
                    r2, A2, g2, n2 = normal_equations(model, vs, theta, HUBER_PX, cover=cover)
                    assert n2 == n_img
                    np.testing.assert_array_equal(r2, r)
                    np.testing.assert_allclose(A2, A, rtol=1e-10, atol=1e-9 * np.abs(A).max())
                    np.testing.assert_allclose(g2, g, rtol=1e-10, atol=1e-9 * np.abs(g).max())
            # the two losses weigh the cover rows differently, the outline's alike
            _, wh = _robust(r, n_img)
            _, wc = _robust(r, n_img, n_out)
            np.testing.assert_array_equal(wh[:n_out], wc[:n_out])
            assert not np.allclose(wh[n_out:n_img], wc[n_out:n_img])


def test_the_packed_image_residuals_match_the_per_view_ones(walk):
    """All views in one kernel call (``make_views``' ``ViewList``) against one call per
    view (a plain list), trial rows and finite-difference rows (which reuse row 0's work
    for the capsules they leave)."""
    from hullskel.worker.rigid.fit.energy import image_residuals

    model = BodyModel(walk.joints, segment_lengths_of(walk.joints), 1750.0, walk.rig.up)
    rng = np.random.default_rng(8)
    theta = rng.normal(0.0, 0.2, (3, N_PARAMS))
    fd = np.vstack([theta[:1], theta[:1] + np.diag(FD_STEP)])
    for scale in (0.25, 0.5):
        views = make_views(walk.rig, walk.silhouettes, scale)
        for th in (theta, fd):
            pose = model.pose(th)
            a, na = image_residuals(model, views, pose)
            b, nb = image_residuals(model, list(views), pose)
            assert na == nb
            np.testing.assert_array_equal(a, b)


def test_the_windowed_outside_distance_is_the_whole_images_inside_and_a_bound_beyond(walk):
    """``dt_out`` in a window around the silhouette: inside the window the lookup is the
    whole image's transform; beyond it an upper bound that grows away from it, whose
    compiled gradient matches central differences."""
    import cv2
    from hullskel.worker.rigid.fit.energy import _lookup1, bilinear, level_masks, lookup_out
    from hullskel.worker.rigid.fit.jacobian import _lookup_grad

    rng = np.random.default_rng(9)
    for scale in (0.25, 0.5):
        views = make_views(walk.rig, walk.silhouettes, scale)
        masks = level_masks(walk.silhouettes, scale)
        for v, cam in zip(views, walk.rig.cameras, strict=True):
            full = cv2.distanceTransform(
                1 - masks[cam.name].view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
            )
            x0, y0, W, H = v.win()
            h, w = v.dt_out.shape
            assert (W, H) == (full.shape[1], full.shape[0])
            assert w < W  # a window, not the image
            pts = np.column_stack([rng.uniform(-20, W + 20, 4000), rng.uniform(-20, H + 20, 4000)])
            got, whole = lookup_out(v, pts), bilinear(full, pts)
            inside = (
                (pts[:, 0] >= x0) & (pts[:, 0] <= x0 + w - 1.001)
                & (pts[:, 1] >= y0) & (pts[:, 1] <= y0 + h - 1.001)
            )  # fmt: skip
            assert inside.mean() > 0.2 and (~inside).mean() > 0.2
            np.testing.assert_allclose(got[inside], whole[inside], rtol=0, atol=1e-3)
            assert np.all(got[~inside] >= whole[~inside] - 1e-3)
            win = v.win()
            for p in pts[::97]:
                val, gx, gy = _lookup_grad(v.dt_out, win, p[0], p[1])
                assert val == pytest.approx(_lookup1(v.dt_out, win, p[0], p[1]), abs=1e-9)
                e = 1e-4

                def at(x, y, dt=v.dt_out, win=win):
                    return _lookup1(dt, win, x, y)

                fx = (at(p[0] + e, p[1]) - at(p[0] - e, p[1])) / (2 * e)
                fy = (at(p[0], p[1] + e) - at(p[0], p[1] - e)) / (2 * e)
                # off the seams (bilinear cell edges, the window's edge): the two agree
                if abs(p[0] - round(p[0])) > 2 * e and abs(p[1] - round(p[1])) > 2 * e:
                    assert gx == pytest.approx(fx, abs=1e-4) and gy == pytest.approx(fy, abs=1e-4)


def test_the_shared_halving_and_the_boxed_hole_fill_change_no_mask(walk):
    """``level_masks`` with the half-resolution means shared between the levels, and the
    hole fill done in the silhouette's box, against each level made on its own and the
    carve's fill of the whole level image."""
    import cv2
    from hullskel.worker.hull.carve import fill_silhouette_holes
    from hullskel.worker.rigid.fit.energy import level_masks

    sils = {}
    rng = np.random.default_rng(10)
    for name, s in walk.silhouettes.items():  # punch holes of a few sizes into the body
        s = np.asarray(s, bool).copy()
        ys, xs = np.nonzero(s)
        top = ys.min()
        for k in range(8):
            # two near the top of the box (the head), where a box cut short would miss them
            i = rng.choice(np.flatnonzero(ys < top + 12)) if k < 2 else rng.integers(len(ys))
            r = 2 + 2 * (k % 6)
            s[max(ys[i] - r, 0) : ys[i] + r, max(xs[i] - r, 0) : xs[i] + r] = False
        sils[name] = s
    filled = 0
    for fill in (0, 200, None):
        halves: dict = {}
        for scale, sil_set in ((0.25, walk.silhouettes), (0.25, sils), (0.5, sils)):
            # (the same dict first with other silhouettes: a kept halving is not reused)
            shared = level_masks(sil_set, scale, fill, halves)
            for name, s in sil_set.items():
                s = np.asarray(s, bool)
                m8 = s.view(np.uint8) * np.uint8(255)
                for _ in range(int(round(-np.log2(scale)))):
                    half = (m8.shape[1] // 2, m8.shape[0] // 2)
                    m8 = cv2.resize(m8, half, interpolation=cv2.INTER_AREA)
                want = m8 > 127
                if fill != 0:
                    area = 0.0013 * s.size if fill is None else float(fill)
                    holed, want = (
                        want,
                        fill_silhouette_holes(want, max(int(area * scale * scale), 1)),
                    )
                    filled += int(np.count_nonzero(want & ~holed))
                np.testing.assert_array_equal(shared[name], want)
        assert len(halves) == len(sils)
    assert filled > 100  # the fills did fill holes


def test_the_compiled_costs_and_damped_steps_match_their_numpy_twins():
    from hullskel.worker.rigid.fit.solve import _costs_numpy, _damped_steps

    rng = np.random.default_rng(11)
    R = rng.normal(0.0, 4.0, (3, 500))
    R[:, 300:480] *= 5.0  # cover rows far out, where the two losses part
    for n_out in (None, 300):
        np.testing.assert_allclose(_costs(R, 480, n_out), _costs_numpy(R, 480, n_out), rtol=1e-12)
    assert _costs(R, 480, 300)[0] < _costs(R, 480)[0]  # Cauchy grows slower than Huber
    # and the losses themselves, one residual at a time
    from hullskel.worker.rigid.fit.solve import COVER_CAUCHY_PX, HUBER_PX

    def plain(row, n_img, n_out):
        total = 0.0
        for i, x in enumerate(row):
            a = abs(x)
            if i >= n_img:
                total += 0.5 * x * x
            elif i >= n_out:
                total += 0.5 * COVER_CAUCHY_PX**2 * np.log(1.0 + (a / COVER_CAUCHY_PX) ** 2)
            elif a <= HUBER_PX:
                total += 0.5 * a * a
            else:
                total += HUBER_PX * (a - 0.5 * HUBER_PX)
        return total

    np.testing.assert_allclose(_costs(R, 480, 300), [plain(r, 480, 300) for r in R], rtol=1e-12)
    np.testing.assert_allclose(_costs(R, 480), [plain(r, 480, 480) for r in R], rtol=1e-12)
    J = rng.normal(0.0, 1.0, (300, 27)) * (rng.random((300, 27)) < 0.3)
    A, g = J.T @ J, J.T @ rng.normal(0.0, 1.0, 300)
    lams = (1e-3, 0.1, 10.0)
    D = np.diag(np.diag(A) + 1e-9)
    want = np.array([-np.linalg.solve(A + lm * D, g) for lm in lams])
    np.testing.assert_allclose(_damped_steps(A, g, lams), want, rtol=1e-8, atol=1e-10)
    # a matrix that is not positive definite takes the LAPACK solve
    A2 = A - 2.0 * np.eye(27) * np.abs(A).max()
    want2 = -np.linalg.solve(A2 + 1e-3 * np.diag(np.diag(A2) + 1e-9), g)
    np.testing.assert_allclose(_damped_steps(A2, g, (1e-3,))[0], want2, rtol=1e-8)


@pytest.mark.parametrize("head_scale", [1.0, 1.4, 2.1])
def test_the_head_capsule_is_sized_from_the_silhouettes(walk, head_scale):
    """The fit's own body rendered with its head capsule 1.0x, 1.4x and 2.1x as wide: the
    radius estimate reads the head's half-width across the neck -> head line at the start
    head off the silhouettes (a capsule's is its radius in every view), so it gives the
    rendered factor back; without the head it keeps 1, and the limbs keep theirs."""
    from hullskel.worker.rigid.fit.model import CAPSULE_INDEX, CAPSULES
    from hullskel.worker.rigid.fit.solve import estimate_radius_scale

    scale = np.ones(len(CAPSULES))
    scale[CAPSULE_INDEX["head"]] = head_scale
    L = segment_lengths_of(walk.joints)
    drawn = BodyModel(walk.joints, L, 1750.0, walk.rig.up, scale)
    sils = {c.name: render_mask(drawn, np.zeros(N_PARAMS), c) for c in walk.rig.cameras}
    views = make_views(walk.rig, sils, 0.5)
    model = BodyModel(walk.joints, L, 1750.0, walk.rig.up)
    got = estimate_radius_scale(model, views, walk.joints["head"])
    assert got[CAPSULE_INDEX["head"]] == pytest.approx(head_scale, rel=0.06)
    without = estimate_radius_scale(model, views)
    assert without[CAPSULE_INDEX["head"]] == 1.0
    others = [i for i in range(len(CAPSULES)) if i != CAPSULE_INDEX["head"]]
    assert np.allclose(got[others], without[others])


def test_the_head_half_width_matches_a_pixel_walking_twin(walk):
    """``solve._half_width`` (steps by the inside distance) against walking the silhouette
    pixel by pixel (quarter-pixel steps on ``dt_in > 0``) from the projected head across
    the neck-head line: the same run, to a pixel, in every view."""
    from hullskel.worker.rigid.fit.energy import bilinear, project
    from hullskel.worker.rigid.fit.solve import _half_width

    views = make_views(walk.rig, walk.silhouettes, 0.5)
    head, neck = np.asarray(walk.joints["head"]), np.asarray(walk.joints["neck"])
    for v in views:
        (c, n), z = project(v, np.stack([head, neck]))
        d = (c - n) / np.linalg.norm(c - n)
        perp = np.array([-d[1], d[0]])
        run = 0.0
        for sg in (1.0, -1.0):
            t = 0.0
            while bilinear(v.dt_in, c + sg * (t + 0.25) * perp) >= 0.75:
                t += 0.25
            run += t
        px_per_world = (v.f * v.scale) / float(z[0])
        got = _half_width(v, head, neck) * px_per_world
        assert got == pytest.approx(0.5 * run, abs=1.0), v


def test_a_shadow_on_the_floor_does_not_pull_a_raised_foot_down(monkeypatch):
    """A kick with a cast shadow on the floor (the noise preset's blob, under and between
    the feet): silhouette pixels no body part is near. ``E_cover``'s Cauchy loss lets
    them be; with the Huber loss on them (``COVER_CAUCHY_PX`` = 0, as before) they drag
    the raised foot down to the floor (its ankle ~185 mm off)."""
    import hullskel.worker.rigid.fit.solve as solve
    from hullskel.worker.pipeline import run_frame

    cap = make_capture(
        pose="kick", n_cameras=7, noise={"shadow": 1.0}, seed=22, yaw_deg=251.0, subject="random"
    )

    def errors() -> dict[str, float]:
        res = run_frame(cap.rig, cap.silhouettes, {"fit": True})
        return {
            n: float(np.linalg.norm(np.asarray(res["joints"][n]) - cap.joints[n]))
            for n in JOINT_NAMES
        }

    e = errors()
    assert np.mean(list(e.values())) < 20.0
    assert e["left_ankle"] < 60.0  # the raised foot
    monkeypatch.setattr(solve, "COVER_CAUCHY_PX", 0.0)
    assert errors()["left_ankle"] > 120.0  # the test's premise: the shadow does pull
