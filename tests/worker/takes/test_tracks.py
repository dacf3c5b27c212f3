"""hullskel.worker.takes.tracks over time: left/right decided over the whole take, frames the
fit got wrong flagged and bridged instead of smoothed into their neighbours, held lengths
from trusted frames.  The walking figure is tests/take_fakes.py's (1 Hz gait, Z up)."""

from __future__ import annotations

import numpy as np
import pytest
from hullskel.worker.io.export import JOINT_NAMES, joint_array
from hullskel.worker.takes.tracks import (
    ENERGY_RATIO,
    body_size,
    bridge_frames,
    consistent_left_right,
    flag_frames,
    held_lengths,
    take_tracks,
)
from take_fakes import swapped, walking_joints

FPS = 20.0
LEGS = [JOINT_NAMES.index(f"{s}_{j}") for s in ("left", "right") for j in ("hip", "knee", "ankle")]
FILTER = {"cutoff_hz": 6.0, "order": 4}


def walk(n: int, fps: float = FPS) -> list[dict]:
    return [walking_joints(i / fps) for i in range(n)]


def garbled_legs(joints: dict) -> dict:
    """Both legs collapsed onto the body's midline: a pose wrong altogether, which looks the
    same under either labelling (so it says nothing about left and right)."""
    out = dict(joints)
    for j in ("hip", "knee", "ankle"):
        mid = (np.asarray(joints[f"left_{j}"]) + np.asarray(joints[f"right_{j}"])) / 2
        out[f"left_{j}"] = out[f"right_{j}"] = mid.tolist()
    return out


def test_a_wrong_first_frame_is_not_carried_past_a_frame_that_breaks_the_chain():
    # The real capture's failure: frame 0 came in with its legs swapped, the greedy
    # frame-to-previous rule relabelled frames 1-14 to agree with it until a garbled frame
    # broke the chain, and the majority vote then could not put both halves right.
    frames = walk(20)
    frames[0] = swapped(frames[0], "legs")
    frames[10] = garbled_legs(frames[10])
    truth = joint_array(walk(20))
    Q, swaps = consistent_left_right(joint_array(frames))
    good = [f for f in range(20) if f != 10]
    np.testing.assert_allclose(Q[good], truth[good])
    assert swaps[:, 0].nonzero()[0].tolist() == [0]
    assert not swaps[:, 1].any()


def test_a_mislabelled_run_is_relabelled_wherever_it_sits():
    frames = walk(30)
    for f in range(12, 17):  # five frames in a row, legs and arms
        frames[f] = swapped(swapped(frames[f], "legs"), "arms")
    frames[22] = swapped(frames[22], "arms")
    Q, swaps = consistent_left_right(joint_array(frames))
    np.testing.assert_allclose(Q, joint_array(walk(30)))
    assert swaps[:, 0].nonzero()[0].tolist() == list(range(12, 17))
    assert swaps[:, 1].nonzero()[0].tolist() == [*range(12, 17), 22]


def test_flagged_by_energy_and_by_a_jump():
    P = joint_array(walk(20))
    energies = np.full(20, 10.0)
    energies[5] = 10.0 * ENERGY_RATIO * 1.2
    energies[6] = 10.0 * ENERGY_RATIO * 0.9  # high, but not that high
    P[14] += [0.0, 0.3 * body_size(P), 0.0]  # the whole body 30% of its size off for a frame
    flagged, why = flag_frames(P, FPS, energies)
    assert flagged.nonzero()[0].tolist() == [5, 14]
    assert why[5] == "energy" and why[14] == "jump" and why[6] == ""
    # a smooth walk alone flags nothing, nor do frames without energies (no fit)
    flagged, _ = flag_frames(joint_array(walk(20)), FPS, np.full(20, np.nan))
    assert not flagged.any()


def test_bridging_replaces_short_runs_only():
    P = joint_array(walk(40))
    truth = P.copy()
    P[[3, 4]] += 300.0
    P[20:35] += 300.0  # 15 frames = 0.75 s: longer than MAX_BRIDGE_S, kept as they are
    P[38:] += 300.0  # the last two frames: nothing after them, they take frame 37's pose
    flagged = np.zeros(40, bool)
    flagged[[3, 4, 38, 39]] = True
    flagged[20:35] = True
    Q, bridged = bridge_frames(P, flagged, FPS)
    assert bridged.nonzero()[0].tolist() == [3, 4, 38, 39]
    a, b = truth[2], truth[5]
    np.testing.assert_allclose(Q[3], a + (b - a) / 3)
    np.testing.assert_allclose(Q[20:35], P[20:35])
    np.testing.assert_allclose(Q[38:], truth[[37, 37]])
    # a flagged start longer than MAX_BRIDGE_S is kept as it came
    flagged[:] = False
    flagged[:8] = True
    Q, bridged = bridge_frames(P, flagged, FPS)
    assert not bridged[:8].any()
    np.testing.assert_allclose(Q[:8], P[:8])


def test_a_wrong_frame_does_not_leak_into_its_neighbours_through_the_filter():
    # A frame the fit got wrong (legs swapped and the pose 400 mm off, energy twice the
    # take's, as on the real capture) among good ones: the take's tracks must be as good
    # as the good frames, and the wrong frame itself put back near the truth.
    n = 40
    frames = walk(n)
    frames[20] = swapped(frames[20], "legs")
    P = joint_array(frames)
    P[20, LEGS] += [0.0, 400.0, 0.0]
    energies = np.full(n, 10.0)
    energies[20] = 22.0
    truth = joint_array(walk(n))
    out = take_tracks(P, FPS, energies, FILTER)
    assert out.flagged.nonzero()[0].tolist() == [20] and out.bridged[20]
    err = np.linalg.norm(out.joints - truth, axis=2).max(axis=1)
    assert err[17:24].max() < 25.0, err[17:24].round()
    # the frames as they were, only relabelled and filtered, spread the wrong frame
    from hullskel.worker.takes.tracks import butterworth_filter

    old = butterworth_filter(consistent_left_right(P)[0], FPS)
    assert np.linalg.norm(old - truth, axis=2).max(axis=1)[18:23].max() > 50.0
    # smooth=False: every frame keeps its joints, the flags are still given
    raw = take_tracks(P, FPS, energies, FILTER, smooth=False)
    assert raw.flagged[20] and not raw.bridged.any()
    np.testing.assert_allclose(raw.joints[19], truth[19])


def test_held_lengths_prefer_the_fit_and_skip_frames_it_got_wrong():
    P = joint_array(walk(5))
    P[1, JOINT_NAMES.index("head")] += [0, 0, 900.0]  # a wrong frame ...
    energies = np.array([10.0, 30.0, 10.0, 11.0, 9.0])  # ... that its energy gives away
    fitted = [{"neck_head": 210.0}, {"neck_head": 999.0}, {"neck_head": 212.0}, None, {}]
    L, used = held_lengths(P, fitted, energies)
    assert used.tolist() == [True, False, True, True, True]
    # the fit's own lengths where given (210, 212), the measured 200 elsewhere
    assert L["neck_head"] == pytest.approx(np.median([210.0, 212.0, 200.0, 200.0]))
    assert L["torso_neck"] == pytest.approx(400.0)
    L, used = held_lengths(P)  # no energies: every frame, measured on the joints
    assert used.all() and L["neck_head"] == pytest.approx(200.0)


def test_a_wrong_run_too_long_to_bridge_is_kept_apart_from_the_filter():
    n = 60
    P = joint_array(walk(n))
    truth = P.copy()
    P[25:33] += [0.0, 0.0, 400.0]  # 8 frames (0.4 s) the fit got wrong
    energies = np.full(n, 10.0)
    energies[25:33] = 25.0
    out = take_tracks(P, FPS, energies, FILTER)
    assert out.flagged.nonzero()[0].tolist() == list(range(25, 33)) and not out.bridged.any()
    np.testing.assert_allclose(out.joints[25:33], P[25:33])  # flagged, left as they came
    err = np.linalg.norm(out.joints - truth, axis=2).max(axis=1)
    assert np.r_[err[:25], err[33:]].max() < 25.0


def test_frames_the_fit_got_wrong_count_little_for_left_and_right():
    # Frames 0-9 are one continuous stretch, cut from the rest by a garbled frame: its first
    # six came in with their legs swapped and an energy far above the take's, the next four
    # right.  By count the swapped labels would win the stretch and relabel its good frames;
    # weighted by trust they do not.
    frames = walk(30)
    for f in range(6):
        frames[f] = swapped(frames[f], "legs")
    frames[10] = garbled_legs(frames[10])
    energies = np.full(30, 10.0)
    energies[:6] = 25.0
    out = take_tracks(joint_array(frames), FPS, energies, None, smooth=False)
    good = [f for f in range(30) if f != 10]
    np.testing.assert_allclose(out.joints[good], joint_array(walk(30))[good])
    assert out.swaps[:, 0].nonzero()[0].tolist() == list(range(6))
