"""Labelling hypotheses of the fit for bodies that are not upright, and the rigid stage's
non-upright frame (``skeleton._body_frame``, ``skeleton._tip_thickness``)."""

from __future__ import annotations

import numpy as np
import pytest
from hullskel.worker.joint_set import JOINT_NAMES, segment_lengths_of
from hullskel.worker.rigid.fit.solve import (
    _ARM,
    _LEG,
    _head_on_chain_arms_hanging,
    _limb_to,
    _swap,
    hypotheses,
    relabel_hypotheses,
)
from hullskel.worker.synthetic.body import posed_body

UP = np.array([0.0, 0.0, 1.0])


def _mpjpe(a: dict, b: dict) -> float:
    return float(
        np.mean([np.linalg.norm(np.asarray(a[n]) - np.asarray(b[n])) for n in JOINT_NAMES])
    )


def _chains(J: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The five curve-skeleton chains a rigid stage links, root first, densely sampled:
    the spine from the torso on through the head's centre, each arm from the neck to the
    fingertips (a hand a third of the arm long past the wrist, ANTHROPOMETRY.md's 0.108 H),
    each leg from the torso to the toes (pointed: a quarter of the leg past the ankle)."""

    def poly(*pts: np.ndarray) -> np.ndarray:
        out = [
            np.linspace(a, b, 20, endpoint=False) for a, b in zip(pts[:-1], pts[1:], strict=True)
        ]
        return np.vstack([*out, pts[-1][None]])

    def beyond(a: np.ndarray, b: np.ndarray, length: float) -> np.ndarray:
        return b + length * (b - a) / np.linalg.norm(b - a)

    L = segment_lengths_of(J)
    arm, leg = L["shoulder_elbow"] + L["elbow_wrist"], L["hip_knee"] + L["knee_ankle"]
    past = 0.03 * leg / 0.491  # the head's chain ends 0.03 statures past its centre
    c = {"spine": poly(J["torso"], J["neck"], J["head"], beyond(J["neck"], J["head"], past))}
    for s in ("left", "right"):
        hand = beyond(J[f"{s}_elbow"], J[f"{s}_wrist"], 0.33 * arm)
        c[f"{s}_arm"] = poly(J["neck"], J[f"{s}_shoulder"], J[f"{s}_elbow"], J[f"{s}_wrist"], hand)
        toe = beyond(J[f"{s}_knee"], J[f"{s}_ankle"], 0.25 * leg)
        c[f"{s}_leg"] = poly(J["torso"], J[f"{s}_hip"], J[f"{s}_knee"], J[f"{s}_ankle"], toe)
    return c


def _turned(J: dict[str, np.ndarray], deg: float) -> dict[str, np.ndarray]:
    """The joints turned ``deg`` about the horizontal x axis through the torso."""
    t = np.radians(deg)
    R = np.array([[1.0, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    o = J["torso"]
    return {n: o + R @ (np.asarray(v) - o) for n, v in J.items()}


@pytest.fixture(scope="module")
def body():
    return {n: np.asarray(v, float) for n, v in posed_body("walk").joints.items()}


def test_an_upright_body_gets_no_relabelling(body):
    """Upright (the common case): no relabelling is tried, the hypotheses stay the four
    left/right swaps of the rigid answer (nothing added to an upright frame's fit)."""
    L = segment_lengths_of(body)
    assert relabel_hypotheses(body, _chains(body), L, UP) == []
    names = [h[0] for h in hypotheses(body, _chains(body), L, UP)]
    assert names == ["rigid", "arms_swapped", "legs_swapped", "both_swapped"]


@pytest.mark.parametrize("deg", [90.0, 180.0])
def test_arms_taken_for_legs_are_relabelled(body, deg):
    """Sideways or upside down, the rigid stage took the arms' chains for legs and the
    legs' for arms (its joints on the wrong chains: hundreds of mm off). One relabelling
    starts within a few mm of the true pose (its joints along the right chains, exact
    lengths); the rigid answer is far off."""
    truth = _turned(body, deg)
    true_chains = _chains(truth)
    L = segment_lengths_of(truth)
    rigid = dict(truth)
    for s in ("left", "right"):  # the rigid stage's elbows and wrists on the legs, and back
        rigid[f"{s}_elbow"], rigid[f"{s}_knee"] = truth[f"{s}_knee"], truth[f"{s}_elbow"]
        rigid[f"{s}_wrist"], rigid[f"{s}_ankle"] = truth[f"{s}_ankle"], truth[f"{s}_wrist"]
    segments = dict(true_chains)
    for s in ("left", "right"):
        segments[f"{s}_arm"], segments[f"{s}_leg"] = (
            true_chains[f"{s}_leg"],
            true_chains[f"{s}_arm"],
        )
    assert _mpjpe(rigid, truth) > 150.0  # the premise: a wrong labelling
    hyps = relabel_hypotheses(rigid, segments, L, UP)
    names = [h[0] for h in hyps]
    # the rigid labels placed anew first, then relabellings, each with its mirror
    assert names[:2] == ["head_from_spine_rebuilt", "head_from_spine_rebuilt_mirrored"], names
    assert all(n.startswith("head_from_") for n in names), names
    best = min(_mpjpe(H, truth) for n, H in hyps if "rebuilt" not in n)
    assert best < 25.0, best


def test_a_head_taken_for_a_foot_turns_the_trunk_end_for_end(body):
    """Upside down, the rigid stage put its pelvis where the chest is (its trunk mirrored:
    the neck at the hips) and labelled a leg's chain the spine, the spine's a leg: the
    relabelling that takes the head from that leg's chain turns the trunk over."""
    truth = _turned(body, 150.0)
    chains = _chains(truth)
    L = segment_lengths_of(truth)
    hip_mid = 0.5 * (truth["left_hip"] + truth["right_hip"])
    a = (truth["neck"] - hip_mid) / np.linalg.norm(truth["neck"] - hip_mid)
    centre = 0.5 * (truth["neck"] + hip_mid)
    rigid = {n: v - 2.0 * float((v - centre) @ a) * a for n, v in truth.items()}
    segments = dict(chains)
    segments["spine"], segments["left_leg"] = chains["left_leg"], chains["spine"]
    assert _mpjpe(rigid, truth) > 150.0
    hyps = dict(relabel_hypotheses(rigid, segments, L, UP))
    assert any(n.startswith("head_from_left_leg_") for n in hyps), list(hyps)
    best = min(_mpjpe(H, truth) for n, H in hyps.items() if n.startswith("head_from_left_leg_"))
    assert best < 40.0, best


def test_an_upright_answer_whose_chains_end_beyond_reach_is_relabelled(body):
    """The rigid stage took an upside-down body for an upright one (its trunk mirrored
    the right way up, as a curled roll can look): its chains' ends lie far beyond its
    limbs' reach, so it is relabelled although its trunk is upright; the trunk turned over
    starts at the true pose. Each relabelling comes with its mirror (left/right)."""
    truth = _turned(body, 180.0)
    L = segment_lengths_of(truth)
    o = truth["torso"]
    rigid = {n: v - 2.0 * float((v - o) @ UP) * UP for n, v in truth.items()}
    hyps = relabel_hypotheses(rigid, _chains(truth), L, UP)
    names = [h[0] for h in hyps]
    assert hyps and any(n.endswith("_mirrored") for n in names), names
    assert min(_mpjpe(H, truth) for _, H in hyps) < 25.0
    for name, H in hyps:
        if name.endswith("_mirrored"):
            plain = dict(hyps)[name[: -len("_mirrored")]]
            assert all(np.allclose(H[n], _swap(plain, _ARM + _LEG)[n]) for n in JOINT_NAMES)


def test_an_arm_reaching_forward_taken_for_a_leg_is_relabelled(body):
    """Upright, the left arm punching forward at shoulder height, four cameras: the hull
    merges the legs into one column (one leg chain) and the other arm into the trunk (a
    stub down to the hip); the rigid stage took the punching arm's chain for the left leg
    and the stub for the left arm. Every chain ends within its limb's reach, but a leg's
    ends above its hip: the relabellings are tried, and one puts the arm on its chain."""
    truth = dict(body)
    L = segment_lengths_of(truth)
    lat = truth["left_shoulder"] - truth["right_shoulder"]
    fwd = np.cross(lat, UP) / np.linalg.norm(np.cross(lat, UP))
    truth["left_elbow"] = truth["left_shoulder"] + L["shoulder_elbow"] * fwd
    truth["left_wrist"] = truth["left_elbow"] + L["elbow_wrist"] * fwd
    chains = _chains(truth)
    stub = np.linspace(truth["neck"], truth["right_hip"] + 0.3 * lat, 30)
    segments = dict(chains, left_leg=chains["left_arm"], left_arm=stub, right_arm=stub)
    rigid = dict(truth)
    rigid["left_knee"], rigid["left_ankle"] = truth["left_elbow"], truth["left_wrist"]
    for s in ("left", "right"):
        rigid[f"{s}_elbow"] = 0.5 * (truth[f"{s}_shoulder"] + stub[-1])
        rigid[f"{s}_wrist"] = stub[-1]

    def arm_error(J: dict[str, np.ndarray]) -> float:
        return max(np.linalg.norm(J[n] - truth[n]) for n in ("left_elbow", "left_wrist"))

    assert arm_error(rigid) > 300.0  # the premise: the arm on the leg's chain
    assert relabel_hypotheses(truth, chains, L, UP) == []  # the true labels: none
    hyps = relabel_hypotheses(rigid, segments, L, UP)
    assert hyps, "a leg above its hip must be relabelled"
    assert min(arm_error(H) for _, H in hyps) < 40.0


def test_limb_to_follows_its_chain():
    """Straight chain: both joints on it at the bone lengths from the base. A chain bent at
    a right angle (an elbow) with a hand beyond the wrist: the middle joint at the bend,
    the distal one at the wrist, the hand not taken for the forearm."""
    base = np.zeros(3)
    straight = np.linspace([0.0, 0, 0], [0.0, 0, -900.0], 91)
    m, d = _limb_to(base, straight, 300.0, 250.0, 100.0, np.array([0.0, 0, -1]))
    assert np.allclose(m, [0, 0, -300.0]) and np.allclose(d, [0, 0, -550.0])
    upper = np.linspace([0.0, 0, 0], [300.0, 0, 0], 31)
    fore = np.linspace([300.0, 0, 0], [300.0, 250.0, 0], 26)[1:]
    hand = np.linspace([300.0, 250.0, 0], [300.0, 330.0, 0], 9)[1:]
    path = np.vstack([upper, fore, hand])
    m, d = _limb_to(base, path, 300.0, 250.0, 80.0, np.array([0.0, 0, -1]))
    assert np.linalg.norm(m - [300.0, 0, 0]) < 1.0, m
    assert np.linalg.norm(d - [300.0, 250.0, 0]) < 1.0, d
    # lengths are the model's, whatever the chain: the bones keep them
    assert np.linalg.norm(m - base) == pytest.approx(300.0)
    assert np.linalg.norm(d - m) == pytest.approx(250.0)


def test_tip_thickness_reaches_past_a_thin_end_but_not_into_another_branch():
    """A head whose skeleton runs on to the top of the skull (thin there) is as thick as
    its centre within the reach; a hand held by that head does not take its thickness
    (the head's points lie nearer the root along the skeleton)."""
    from hullskel.worker.rigid.skeleton import _tip_thickness

    head = np.linspace([0.0, 0, 0], [0.0, 0, 300.0], 31)  # root at 0, tip at 300
    z = head[:, 2]
    # trunk 90 mm thick up to z 150, a neck (30), the head's centre at z 240 (60), thinning
    # to 10 mm at the tip where the skeleton meets the skull's top
    th_head = np.select(
        [z < 150.0, z < 200.0], [90.0, 30.0], 60.0 - 50.0 * np.abs(z - 240.0) / 60.0
    )
    arm = np.linspace([40.0, 0, 0], [40.0, 0, 290.0], 30) + [0, 30.0, 0]  # beside it
    th_arm = np.full(len(arm), 12.0)
    pts = np.vstack([head, arm])
    th = np.r_[th_head, th_arm]
    arc = np.r_[head[:, 2], 600.0 + arm[:, 2]]  # the arm comes round from far along
    tips = np.array([30, len(pts) - 1])
    out = _tip_thickness(pts, th, arc, tips, 80.0)
    assert out[0] == pytest.approx(60.0)  # the head's centre, not its thin end (10)
    assert th[30] < 15.0
    assert out[1] == pytest.approx(12.0)  # the hand stays thin beside the head


def _frame(clip: str, t: float, **kw):
    from hullskel.worker.synthetic.capture import make_capture
    from hullskel.worker.synthetic.mocap import clip_frames

    try:
        fr = clip_frames(clip, "deepmimic")
    except FileNotFoundError:
        pytest.skip(f"DeepMimic clip {clip!r} absent")
    return make_capture(fr[int(t * (len(fr) - 1))], n_cameras=7, seed=4, **kw)


@pytest.mark.parametrize(
    ("t", "kw"),
    [(0.45, {}), (0.4, {"yaw_deg": 75.0, "subject": "random"})],
    ids=["legs_apart", "thin_head_tip"],
)
def test_upside_down_cartwheel_is_labelled_in_the_bodys_frame(t, kw):
    """Bench dev frames, a cartwheel past the vertical (127-139 deg from up). Legs apart:
    one foot is below the trunk's centre, which the old rule (every foot above it) took
    for an upright body (787 mm MPJPE after the fit). A random subject turned 75 deg: the
    head's skeleton runs on to the top of the skull, thin as a hand there, so no tip
    looked like a head (758 mm). Both are now labelled upside down, and fitted."""
    from hullskel.worker.pipeline import run_frame

    cap = _frame("cartwheel", t, **kw)
    r = run_frame(cap.rig, cap.silhouettes, {})
    assert any("not upright" in w for w in r["warnings"]), r["warnings"]
    err = [float(np.linalg.norm(np.asarray(r["joints"][n]) - cap.joints[n])) for n in JOINT_NAMES]
    assert np.mean(err) < 100.0, err


def test_a_head_taken_for_an_arm_over_a_low_spine_gets_a_hanging_start():
    """Standing with the arms against the trunk (merged in the hull), the rigid stage may
    take the head's chain for the left arm and end its spine on the left shoulder, the
    trunk a head's length low (test generator frame, standing under noise: neck 148 mm
    low). The head-from-arm start keeps that low neck and follows the arm up the spine;
    the hanging start slides the trunk up under the head and lets the arms hang."""
    T = {n: np.asarray(v, float) for n, v in posed_body("stand").joints.items()}
    L = segment_lengths_of(T)
    true = _chains(T)
    rigid = dict(T)
    for n in ("torso", "neck", "left_shoulder", "right_shoulder", "left_hip", "right_hip"):
        rigid[n] = T[n] - 0.8 * L["neck_head"] * UP
    to_shoulder = T["left_shoulder"] - rigid["neck"]
    rigid["head"] = rigid["neck"] + L["neck_head"] * to_shoulder / np.linalg.norm(to_shoulder)
    chains = dict(true)
    chains["spine"] = np.linspace(rigid["torso"], T["left_shoulder"], 30)
    chains["left_arm"] = np.vstack([np.linspace(rigid["neck"], T["head"], 20), true["spine"][-10:]])
    rigid["left_elbow"], rigid["left_wrist"] = chains["left_arm"][10], chains["left_arm"][-1]
    hyps = dict(h[:2] for h in hypotheses(rigid, chains, L, UP))
    assert _mpjpe(hyps["head_from_left_arm_hanging"], T) < 20.0
    others = [_mpjpe(H, T) for name, H in hyps.items() if name != "head_from_left_arm_hanging"]
    assert min(others) > 100.0
    # a chain that ends below where the head would sit gives no such start
    low = rigid["neck"] + 0.5 * L["neck_head"] * UP
    assert _head_on_chain_arms_hanging(rigid, low, L, UP) is None
