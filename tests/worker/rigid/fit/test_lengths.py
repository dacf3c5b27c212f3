"""The free-length fit's start: lengths measured on the rigid joints, the chain's stature,
and a body far from the sheet's proportions (``Subject.stylised``) measured end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hullskel.worker.joint_set import JOINT_NAMES, segment_lengths_of
from hullskel.worker.rigid.fit.solve import (
    CHAIN_PARTS,
    MEASURED_CLIP,
    MEASURED_DEADBAND,
    chain_stature,
    measured_lengths,
)
from hullskel.worker.rigid.priors import LENGTH_RATIOS, segment_lengths
from hullskel.worker.synthetic.body import DEFAULT_PROPORTIONS, Subject, posed_body
from hullskel.worker.synthetic.capture import make_capture

LEGS = ("hip_knee", "knee_ankle")
ARMS = ("shoulder_elbow", "elbow_wrist")


def naive_measured(joints: dict, prior: dict, lo: float, hi: float, band: float) -> dict:
    """Plain twin of ``measured_lengths``: each limb's two bones and ``torso_neck`` scaled
    by the measured / prior ratio of their sum, clipped, moved ``band`` (log) towards 1;
    the others the prior's."""
    m = segment_lengths_of(joints)
    out = dict(prior)
    for group in (LEGS, ARMS, ("torso_neck",)):
        ratio = sum(m[k] for k in group) / sum(prior[k] for k in group)
        ratio = min(max(ratio, lo), hi)
        if ratio > math.exp(band):
            ratio = ratio / math.exp(band)
        elif ratio < math.exp(-band):
            ratio = ratio * math.exp(band)
        else:
            ratio = 1.0
        for k in group:
            out[k] = prior[k] * ratio
    return out


@pytest.mark.parametrize("seed", [6, 22, 31])
def test_measured_lengths_take_the_limbs_and_trunk_of_the_joints(seed):
    body = posed_body("a_pose", "stylised", rng=seed)
    H = body.subject.height
    prior = segment_lengths(H)
    truth = body.subject.segment_lengths()
    for band in (MEASURED_DEADBAND, 0.2):
        want = naive_measured(body.joints, prior, *MEASURED_CLIP, band)
        assert measured_lengths(body.joints, prior, deadband=band) == pytest.approx(want, rel=1e-12)
    # a band wider than any departure: the prior
    assert measured_lengths(body.joints, prior, deadband=1.0) == pytest.approx(prior, rel=1e-12)
    got = measured_lengths(body.joints, prior, deadband=0.0)
    # a stylised body's legs (0.70-0.80 of the sheet's) and trunk are its own
    assert sum(got[k] for k in LEGS) == pytest.approx(sum(truth[k] for k in LEGS), rel=1e-9)
    assert got["torso_neck"] == pytest.approx(truth["torso_neck"], rel=1e-9)
    assert sum(got[k] for k in LEGS) < 0.85 * sum(prior[k] for k in LEGS)
    # the split of a limb stays the prior's; the rest is the prior
    for a, b in (LEGS, ARMS):
        assert got[a] / got[b] == pytest.approx(prior[a] / prior[b], rel=1e-12)
    for k in ("neck_head", "torso_hip", "neck_shoulder"):
        assert got[k] == prior[k]


def test_measured_lengths_are_clipped():
    J = posed_body("stand", None).joints
    H = 1750.0
    prior = segment_lengths(H)
    # the same joints read against a prior for a body twice as tall: every measured group
    # is at half the prior, so held at the clip's lower end
    small = measured_lengths(J, segment_lengths(2 * H), deadband=0.0)
    for group in (LEGS, ARMS, ("torso_neck",)):
        for k in group:
            assert small[k] == pytest.approx(2 * prior[k] * MEASURED_CLIP[0], rel=1e-12)
    big = measured_lengths(J, segment_lengths(0.5 * H))
    for k in LEGS:
        want = 0.5 * prior[k] * MEASURED_CLIP[1] / math.exp(MEASURED_DEADBAND)
        assert big[k] == pytest.approx(want, rel=1e-12)
    # the same joints against their own stature's prior: the average subject is within
    # the band of the sheet, so the prior stands
    assert measured_lengths(J, prior) == prior


def test_measured_lengths_keep_the_prior_without_a_measure():
    J = {n: np.zeros(3) for n in JOINT_NAMES}  # every bone of length 0: nothing measured
    prior = segment_lengths(1700.0)
    assert measured_lengths(J, prior) == prior


def test_chain_stature_of_a_crouch_is_its_stature():
    # the generator's average proportions give the ankle-to-head chain the sheet's 0.836
    chain = sum(DEFAULT_PROPORTIONS[k] for k in ("thigh", "shank", "head", "neck")) - 0.06
    assert chain == pytest.approx(sum(LENGTH_RATIOS[k] for k in CHAIN_PARTS), abs=0.006)
    H = 1750.0
    body = posed_body("crouch", Subject(height=H))
    extent = float(body.bounds()[1][2] - body.bounds()[0][2])
    assert extent < 0.85 * H  # a crouch's extent along up is short of its stature
    got = chain_stature(body.joints, segment_lengths(extent), extent)
    assert got == pytest.approx(H, rel=0.01)
    # standing, the chain and the extent agree
    stand = posed_body("stand", Subject(height=H))
    assert chain_stature(stand.joints, segment_lengths(H), H) == pytest.approx(H, rel=0.01)


def test_chain_stature_without_joints_is_the_height():
    J = {n: np.zeros(3) for n in JOINT_NAMES}
    assert chain_stature(J, segment_lengths(1600.0), 1600.0) == 1600.0


def test_stylised_subject_is_far_from_the_sheet_and_stands_its_stature():
    for seed in range(5):
        s = Subject.stylised(seed)
        p = s.proportions
        legs = (p["thigh"] + p["shank"]) / (
            DEFAULT_PROPORTIONS["thigh"] + DEFAULT_PROPORTIONS["shank"]
        )
        assert 0.67 < legs < 0.83
        assert 1.3 <= p["head_size"] <= 1.6
        assert 1.0 <= p["head_width"] / p["head_size"] <= 1.4
        assert 0.8 <= p["upper_arm"] / DEFAULT_PROPORTIONS["upper_arm"] <= 1.2
        body = posed_body("stand", s)
        lo, hi = body.bounds()
        assert lo[2] == pytest.approx(0.0, abs=1e-6)
        assert hi[2] == pytest.approx(s.height, rel=0.003)
    # the default and random subjects are as before: no head_size, the sheet's head
    assert not {"head_size", "head_width"} & set(Subject.random(3).proportions)


def test_fit_measures_a_stylised_body():
    """Legs at 0.71 of the sheet's for the stature: the fit from the sheet's lengths measured
    them at 1.26x the truth (the hips 0.1 H high, 65 mm MPJPE); now within 10 %."""
    from hullskel.worker.pipeline import run_frame

    cap = make_capture("stand", n_cameras=7, seed=22, subject="stylised", yaw_deg=30.0)
    truth = cap.truth["segment_lengths"]
    assert sum(truth[k] for k in LEGS) < 0.75 * sum(
        segment_lengths(cap.body.subject.height)[k] for k in LEGS
    )
    res = run_frame(cap.rig, cap.silhouettes, {"resolution": 128})
    got = res["fit"]["lengths"]
    legs = sum(got[k] for k in LEGS) / sum(truth[k] for k in LEGS)
    assert 0.9 < legs < 1.1
    err = np.mean(
        [np.linalg.norm(np.asarray(res["joints"][n]) - cap.joints[n]) for n in JOINT_NAMES]
    )
    assert err < 30.0
