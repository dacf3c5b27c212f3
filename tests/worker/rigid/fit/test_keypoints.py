"""The fit's 2-D keypoint term (``worker/rigid/fit/keypoints.py``) against plain twins."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hullskel.worker.joint_set import JOINT_NAMES, segment_lengths_of
from hullskel.worker.params import InputError, keypoint_camera_errors, parse_params
from hullskel.worker.rigid.fit import fit_body
from hullskel.worker.rigid.fit.energy import make_views
from hullskel.worker.rigid.fit.jacobian import normal_equations, residuals_and_jacobian
from hullskel.worker.rigid.fit.keypoints import (
    BLAZEPOSE_JOINTS,
    SCALE_PX,
    W_KP,
    from_blazepose,
    make_keypoints,
)
from hullskel.worker.rigid.fit.model import N_PARAMS, N_PARAMS_FREE, BodyModel
from hullskel.worker.rigid.fit.solve import HUBER_PX, _normal_equations, _robust
from hullskel.worker.synthetic.capture import make_capture

SIDES = ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")
ROOT = Path(__file__).resolve().parents[4]


@pytest.fixture(scope="module", params=[False, True], ids=["pinhole", "distortion"])
def cap(request):
    return make_capture("walk", n_cameras=7, seed=3, distortion=request.param)


def naive_project(cam, X: np.ndarray) -> np.ndarray:
    """World point (3,) -> full-res px (x, y) by OpenCV's own projectPoints."""
    rvec, _ = cv2.Rodrigues(np.asarray(cam.R, np.float64))
    uv, _ = cv2.projectPoints(
        np.asarray(X, np.float64)[None], rvec, np.asarray(cam.t, np.float64).reshape(3),
        np.asarray(cam.K, np.float64), np.asarray(cam.dist, np.float64),
    )  # fmt: skip
    return uv[0, 0]


def naive_residuals(rig, kps: dict, joints: dict, c: float = SCALE_PX, w0: float = W_KP):
    """Plain Python: per camera (rig order), per keypoint (given order), the two residuals
    ``sqrt(w) s(e) d``, ``s(e) = sqrt(2 rho(e)) / e``, Cauchy ``rho``; and the cost
    ``sum w rho(e)``."""
    out, cost = [], 0.0
    for cam in rig.cameras:
        for name, (x, y, conf) in kps.get(cam.name, {}).items():
            if conf <= 0.0:
                continue
            d = naive_project(cam, joints[name]) - np.array([x, y])
            e = float(np.hypot(*d))
            rho = 0.5 * c * c * math.log(1.0 + (e / c) ** 2)
            s = math.sqrt(2.0 * rho) / e if e > 0 else 1.0
            w = w0 * conf
            out += list(math.sqrt(w) * s * d)
            cost += w * rho
    return np.array(out), cost


def true_keypoints(rig, joints, rng, noise_px=0.0, names=None):
    names = names or [n for n in JOINT_NAMES if n not in ("torso", "neck")]
    out = {}
    for cam in rig.cameras:
        out[cam.name] = {
            n: [*(naive_project(cam, joints[n]) + rng.normal(0, noise_px, 2)), 0.9] for n in names
        }
    return out


def _posed(model, theta):
    J = model.pose(theta[None]).joints[0]
    return {n: J[i] for i, n in enumerate(JOINT_NAMES)}


def test_the_residuals_and_cost_match_a_plain_python_twin(cap):
    rng = np.random.default_rng(2)
    kps = true_keypoints(cap.rig, cap.joints, rng, noise_px=3.0)
    kps[cap.rig.cameras[0].name]["head"][2] = 0.0  # a zero confidence is left out
    kp = make_keypoints(cap.rig, kps)
    model = BodyModel(cap.joints, segment_lengths_of(cap.joints), 1750.0, cap.rig.up)
    for _ in range(3):
        theta = rng.normal(0.0, 0.2, N_PARAMS)
        theta[:3] = rng.normal(0.0, 20.0, 3)
        r_naive, c_naive = naive_residuals(cap.rig, kps, _posed(model, theta))
        r = kp.residuals(model.pose(theta[None]).joints)[0]
        assert len(r) == len(r_naive) == 2 * (7 * 13 - 1)
        np.testing.assert_allclose(r, r_naive, rtol=1e-7, atol=1e-6)
        assert kp.cost(model.pose(theta[None]).joints)[0] == pytest.approx(c_naive, rel=1e-7)


@pytest.mark.parametrize("n_params", [N_PARAMS, N_PARAMS_FREE])
def test_the_analytic_jacobian_matches_central_differences_of_the_twin(cap, n_params):
    rng = np.random.default_rng(4)
    kps = true_keypoints(cap.rig, cap.joints, rng, noise_px=4.0)
    kp = make_keypoints(cap.rig, kps)
    model = BodyModel(cap.joints, segment_lengths_of(cap.joints), 1750.0, cap.rig.up)
    views = make_views(cap.rig, cap.silhouettes, 0.25)
    h = np.r_[np.full(3, 1e-2), np.full(n_params - 3, 1e-5)]
    for _ in range(2):
        theta = rng.normal(0.0, 0.15, n_params)
        theta[:3] = rng.normal(0.0, 15.0, 3)
        if n_params == N_PARAMS_FREE:
            theta[N_PARAMS:] = rng.uniform(-0.2, 0.2, n_params - N_PARAMS)
        r, J, n_img = residuals_and_jacobian(model, views, theta, keypoints=kp)
        r0, _, _ = residuals_and_jacobian(model, views, theta)
        m = len(r) - len(r0)
        assert m == 2 * 7 * 13
        np.testing.assert_array_equal(r[: len(r0)], r0)  # the other rows untouched
        Jk = J[-m:]
        r_naive, _ = naive_residuals(cap.rig, kps, _posed(model, theta))
        np.testing.assert_allclose(r[-m:], r_naive, rtol=1e-7, atol=1e-6)
        Jn = np.empty((m, n_params))
        for p in range(n_params):
            dp = np.zeros(n_params)
            dp[p] = h[p]
            hi, _ = naive_residuals(cap.rig, kps, _posed(model, theta + dp))
            lo, _ = naive_residuals(cap.rig, kps, _posed(model, theta - dp))
            Jn[:, p] = (hi - lo) / (2 * h[p])
        scale = np.abs(Jn).max(axis=1, keepdims=True) + 1e-6
        assert np.max(np.abs(Jk - Jn) / scale) < 2e-3, np.max(np.abs(Jk - Jn) / scale)
        # the joints move with their chains only: the left wrist's rows ignore the legs
        assert np.count_nonzero(np.abs(Jk).sum(axis=0)) >= 20


def test_the_fused_normal_equations_take_the_keypoint_rows_at_unit_weight(cap):
    rng = np.random.default_rng(6)
    kp = make_keypoints(cap.rig, true_keypoints(cap.rig, cap.joints, rng, noise_px=2.0))
    model = BodyModel(cap.joints, segment_lengths_of(cap.joints), 1750.0, cap.rig.up)
    views = make_views(cap.rig, cap.silhouettes, 0.5)
    theta = rng.normal(0.0, 0.15, N_PARAMS)
    r, J, n_img = residuals_and_jacobian(model, views, theta, keypoints=kp)
    _, w = _robust(r, n_img)
    A, g = _normal_equations(np.ascontiguousarray(J), w, r)
    r2, A2, g2, n2 = normal_equations(model, views, theta, HUBER_PX, kp)
    assert n2 == n_img
    np.testing.assert_array_equal(r2, r)
    np.testing.assert_allclose(A2, A, rtol=1e-10, atol=1e-9 * np.abs(A).max())
    np.testing.assert_allclose(g2, g, rtol=1e-10, atol=1e-9 * np.abs(g).max())
    _, A0, _, _ = normal_equations(model, views, theta, HUBER_PX)
    assert not np.allclose(A0, A2)  # the term is in


def test_blazepose_landmarks_map_to_our_joints():
    lm = np.zeros((33, 5))
    lm[:, 0] = 100.0 + np.arange(33)  # x: index + 100
    lm[:, 1] = 200.0 + 2 * np.arange(33)
    lm[:, 3] = 0.8  # visibility
    lm[:, 4] = 0.5  # presence
    lm[8, 3] = 0.2  # the right ear barely visible
    out = from_blazepose(lm)
    assert set(out) == set(BLAZEPOSE_JOINTS)
    assert "torso" not in out and "neck" not in out
    assert out["left_shoulder"] == [110.5, 221.5, 0.4]  # index 11, half a pixel shifted
    assert out["right_ankle"] == [127.5, 255.5, 0.4]  # index 28
    assert out["left_hip"][2] == pytest.approx(0.4 * BLAZEPOSE_JOINTS["left_hip"][1])
    # the head between the ears (7, 8), at the lower of their confidences
    assert out["head"][:2] == [107.0, 214.5]
    assert out["head"][2] == pytest.approx(0.2 * 0.5 * BLAZEPOSE_JOINTS["head"][1])
    lm[15, 3] = 0.0  # an invisible left wrist is left out
    assert "left_wrist" not in from_blazepose(lm)
    assert from_blazepose(None) == {}
    with pytest.raises(ValueError, match="33"):
        from_blazepose(np.zeros((17, 5)))


@pytest.mark.parametrize(
    ("value", "loc", "msg"),
    [
        ([1, 2], ["params", "keypoints"], "JSON object"),
        ({"cam01": [1, 2, 3]}, ["params", "keypoints", "cam01"], "JSON object"),
        ({"cam01": {"nose": [1, 2, 1]}}, ["params", "keypoints", "cam01", "nose"], "unknown"),
        ({"cam01": {"head": [1, 2]}}, ["params", "keypoints", "cam01", "head"], "3 finite"),
        ({"cam01": {"head": [1, "2", 1]}}, ["params", "keypoints", "cam01", "head"], "3 finite"),
        ({"cam01": {"head": [1, True, 1]}}, ["params", "keypoints", "cam01", "head"], "3 finite"),
        ({"c": {"head": [1, float("inf"), 1]}}, ["params", "keypoints", "c", "head"], "finite"),
        ({"cam01": {"head": [1, 2, 1.5]}}, ["params", "keypoints", "cam01", "head"], "0..1"),
    ],
)
def test_params_keypoints_are_checked(value, loc, msg):
    with pytest.raises(InputError) as exc:
        parse_params({"keypoints": value})
    assert exc.value.loc == loc and msg in exc.value.detail


def test_params_keypoints_round_trip_and_unknown_cameras_are_named():
    kps = {"cam01": {"left_knee": [10, 20.5, 0.5]}}
    p = parse_params({"keypoints": kps})
    assert p.keypoints == {"cam01": {"left_knee": [10.0, 20.5, 0.5]}}
    assert parse_params(p.to_dict()).keypoints == p.keypoints
    assert "keypoints" not in p.extra
    errs = keypoint_camera_errors({"cam01": {}, "camX": {}}, ["cam01", "cam02"])
    assert errs == [
        {"loc": ["params", "keypoints", "camX"], "msg": "no camera named 'camX' in the rig"}
    ]


def _swap(J):
    out = dict(J)
    for j in SIDES:
        out[f"left_{j}"], out[f"right_{j}"] = J[f"right_{j}"], J[f"left_{j}"]
    return out


def _mpjpe(a, b):
    return float(
        np.mean([np.linalg.norm(np.asarray(a[n]) - np.asarray(b[n])) for n in JOINT_NAMES])
    )


def _lr_ok(pred, truth):
    return _mpjpe(pred, truth) < _mpjpe(_swap(pred), truth)


def test_the_labelling_the_keypoints_agree_with_wins():
    """Keypoints labelled as the mirror of the truth (every left keypoint on the right
    joint): the clean silhouettes and the rigid stage (confident) say otherwise, and the
    keypoints' labelling wins: they score the hypotheses. Without them the truth's wins."""
    cap = make_capture("walk", n_cameras=7, seed=3)
    truth = cap.joints
    kps = true_keypoints(cap.rig, _swap(truth), np.random.default_rng(3), noise_px=2.0)
    L = segment_lengths_of(truth)
    args = (cap.rig, cap.silhouettes, truth, 1750.0, None, L, cap.rig.up)
    conf = {"left_right": 1.0}
    alone = fit_body(*args, rigid_confidence=conf)
    mirrored = fit_body(*args, rigid_confidence=conf, keypoints=kps)
    assert _lr_ok(alone.joints, truth)
    assert mirrored.hypothesis.endswith("both_swapped"), mirrored.hypothesis
    assert _lr_ok(mirrored.joints, _swap(truth))
    # the reported energy is the silhouettes' part (a take flags frames by it); the
    # keypoint term's cost is kept beside it
    assert "keypoints" not in alone.energies
    assert 0.0 < mirrored.energies["keypoints"] < mirrored.energies["final"]


def test_noisy_keypoints_with_a_swapped_pair_fix_a_mirrored_start_and_do_no_harm():
    """A mirrored start (the rigid stage confident of it) and keypoints with 2 px noise,
    some dropped and one pair swapped in one view at low confidence: the fit comes out
    with left and right right, no worse than the silhouettes alone."""
    cap = make_capture("walk", n_cameras=4, seed=11, yaw_deg=90.0)
    truth = cap.joints
    rng = np.random.default_rng(3)
    kps = true_keypoints(cap.rig, truth, rng, noise_px=2.0)
    for cam in list(kps)[:2]:
        del kps[cam]["left_elbow"]  # dropped
    c0 = cap.rig.cameras[0].name
    kps[c0]["left_knee"], kps[c0]["right_knee"] = kps[c0]["right_knee"], kps[c0]["left_knee"]
    kps[c0]["left_knee"][2] = kps[c0]["right_knee"][2] = 0.2
    L = segment_lengths_of(truth)
    args = (cap.rig, cap.silhouettes, _swap(truth), 1750.0, None, L, cap.rig.up)
    conf = {"left_right": 1.0}
    alone = fit_body(*args, rigid_confidence=conf)
    both = fit_body(*args, rigid_confidence=conf, keypoints=kps)
    assert _lr_ok(both.joints, truth), both.hypothesis
    assert _mpjpe(both.joints, truth) <= _mpjpe(alone.joints, truth) + 1.0
    assert _mpjpe(both.joints, truth) < 25.0


def test_the_finite_difference_fit_agrees_with_keypoints():
    cap = make_capture("walk", n_cameras=7, seed=3)
    truth = cap.joints
    kps = true_keypoints(cap.rig, truth, np.random.default_rng(8), noise_px=2.0)
    L = segment_lengths_of(truth)
    rng = np.random.default_rng(1)
    model = BodyModel(truth, L, 1750.0, cap.rig.up)
    theta = rng.normal(0.0, 0.12, N_PARAMS)
    theta[:3] = rng.normal(0.0, 15.0, 3)
    start = model.joints_dict(theta)
    fits = [
        fit_body(cap.rig, cap.silhouettes, start, 1750.0, None, L, cap.rig.up, jacobian=j,
                 keypoints=kps)
        for j in ("analytic", "fd")
    ]  # fmt: skip
    assert fits[0].hypothesis == fits[1].hypothesis
    errs = [_mpjpe(f.joints, truth) for f in fits]
    assert max(errs) < 15.0 and abs(errs[0] - errs[1]) < 5.0, errs


def test_the_pipeline_passes_params_keypoints_to_the_fit():
    """``pipeline.run_frame`` with ``params.keypoints`` mirrored (left on right): the
    fitted labelling follows them; without, it does not."""
    from hullskel.worker.pipeline import run_frame

    cap = make_capture("walk", n_cameras=7, seed=3)
    truth = cap.joints
    kps = true_keypoints(cap.rig, _swap(truth), np.random.default_rng(5), noise_px=2.0)
    plain = run_frame(cap.rig, cap.silhouettes, {"resolution": 64})
    given = run_frame(cap.rig, cap.silhouettes, {"resolution": 64, "keypoints": kps})
    J = {k: np.asarray(v) for k, v in plain["joints"].items()}
    Jk = {k: np.asarray(v) for k, v in given["joints"].items()}
    assert _lr_ok(J, truth) and _lr_ok(Jk, _swap(truth)), given["fit"]
    # the summary says how many keypoints joined the energy
    n_kps = sum(1 for cam in kps.values() for v in cam.values() if v[2] > 0)
    assert plain["fit"]["keypoints"] == 0 and given["fit"]["keypoints"] == n_kps > 0


def _bench(script: str, *args: str) -> str:
    r = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), *args],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    return r.stdout


def test_the_synthetic_keypoint_bench_runs():
    out = _bench(
        "keypoints_synthetic.py", "--split", "dev", "--groups", "clean7", "--max-frames", "2",
        "--resolution", "64", "--time-term",
    )  # fmt: skip
    assert "alone mm" in out and "keypoint term" in out and "ms added at the median" in out


def test_the_real_capture_keypoint_mode_runs(tmp_path):
    from hullskel.worker.io.models import VideoExtraMissing, find_models

    if not (ROOT.parent / "shared" / "data" / "pose2sim_demo_singleperson" / "videos").is_dir():
        pytest.skip("the Pose2Sim demo sits in ../shared beside the repo")
    try:
        find_models(verify=False)
    except VideoExtraMissing:
        pytest.skip("the video extra's models are not installed")
    out = _bench(
        "real_capture.py", "--keypoints", "--frames", "0:2:1", "--resolution", "48",
        "--cache", str(tmp_path / "seg"), "--out", str(tmp_path / "r.json"),
    )  # fmt: skip
    assert "single, keypoints" in out and "take, keypoints" in out
    assert sorted(p.name for p in (tmp_path / "seg").iterdir()) == ["done.json", "f000", "f001"]
