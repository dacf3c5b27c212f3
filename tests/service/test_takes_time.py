"""A take uses time (FIT.md "Takes"): lengths held from trusted frames, frames the fit got wrong
flagged and bridged in the tracks, the previous frame's joints passed on as the fit's extra
start (``params.fit_start``).  In process, on a fresh store, with results written as the job
manager writes them; no server."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from hullskel.service import takes as T
from hullskel.service.store import Store
from hullskel.worker.io.export import JOINT_NAMES, joint_array
from hullskel.worker.params import InputError, parse_params
from take_fakes import swapped, walking_joints

FPS = 20.0


@pytest.fixture()
def stores(tmp_path):
    store = Store(tmp_path)
    yield store, T.TakeStore(store)
    store.close()


def new_take(takes: T.TakeStore, hold: int = 3, **kw) -> dict:
    cols = {"params": {}, "fps": FPS, "filter": dict(T.DEFAULT_FILTER), "hold_after": hold, **kw}
    return takes.create(tenant=None, rig_id=None, rig={"cameras": []}, **cols)


def add(store, takes, take, slot, joints=None, energy=None, status="succeeded", **fit) -> str:
    """A frame in ``slot`` whose job ended with ``status``; its result carries ``joints`` and,
    with ``energy``, a ``fit`` summary as the pipeline writes it."""
    params, held = T.frame_job_params(takes, store, take, slot, None)
    job = store.create_job(
        kind="full",
        rig={"cameras": []},
        params=params,
        pngs={"a": b"x"},
        volume=None,
        source_job=None,
        idempotency_key=None,
        request_hash=None,
    )
    takes.add_frame(take["id"], slot, slot, None, job["id"], held)
    if status in ("succeeded", "failed"):
        store.update_job(job["id"], ("queued",), status="running")
        result = {"joints": joints or walking_joints(slot / FPS)}
        if energy is not None:
            result["fit"] = {"hypothesis": "rigid", "energy": energy, "iterations": 9, **fit}
        store.finish_job(
            job["id"],
            status,
            result=json.dumps(result) if status == "succeeded" else None,
            error=None if status == "succeeded" else {"detail": "no body"},
        )
    elif status == "running":
        store.update_job(job["id"], ("queued",), status="running")
    return job["id"]


def state(store, takes, take) -> tuple[dict, list[dict]]:
    take = takes.get(take["id"], None)
    frames = T.frame_states(takes, store, take)
    return T.refresh_lengths(takes, take, frames), frames


def test_a_frame_starts_from_the_previous_frames_joints(stores):
    store, takes = stores
    take = new_take(takes, hold=0)
    add(store, takes, take, 0, energy=10.0)
    params, _ = T.frame_job_params(takes, store, take, 1, None)
    prev = walking_joints(0.0)
    assert params["fit_start"] == {n: prev[n] for n in JOINT_NAMES}
    parse_params(params)  # what the job will be validated with
    assert "fit_start" not in T.frame_job_params(takes, store, take, 1, {"fit": False})[0]
    # no start: the first slot, a previous frame still running or failed, a gap
    add(store, takes, take, 1, status="running")
    assert "fit_start" not in T.frame_job_params(takes, store, take, 2, None)[0]
    assert "fit_start" not in T.frame_job_params(takes, store, take, 0, None)[0]
    assert "fit_start" not in T.frame_job_params(takes, store, take, 5, None)[0]
    add(store, takes, take, 7, status="failed")
    assert "fit_start" not in T.frame_job_params(takes, store, take, 8, None)[0]


def test_a_frame_starts_from_a_recent_frame_further_back(stores):
    # At 60 fps a start from up to 4 frames back (START_MAX_AGE_S) is as good as the frame
    # just before (bench/take_accuracy.py): frames sent faster than they are done use it.
    store, takes = stores
    take = new_take(takes, hold=0, fps=60.0)
    add(store, takes, take, 0, energy=10.0)
    for slot in (1, 2, 3):
        add(store, takes, take, slot, status="running")
    prev = walking_joints(0.0)
    assert T.previous_joints(takes, store, take, 4) == {n: prev[n] for n in JOINT_NAMES}
    add(store, takes, take, 4, status="running")
    assert T.previous_joints(takes, store, take, 5) is None  # slot 0 is 5 frames back
    # the nearest done frame wins when several are
    add(store, takes, take, 5, joints=walking_joints(0.3), energy=10.0)
    near = T.previous_joints(takes, store, take, 7)
    assert near["left_ankle"] == walking_joints(0.3)["left_ankle"]


def test_a_frame_gets_its_start_when_it_is_dispatched(stores):
    # A rig streaming faster than the workers: the frame was sent while the one before ran,
    # so it has no start in its stored params; by the time a worker takes it, it has one.
    store, takes = stores
    take = new_take(takes, hold=0)
    add(store, takes, take, 0, status="running")
    waiting = add(store, takes, take, 1, status="queued")
    stored = takes.job_params(waiting)
    assert "fit_start" not in stored
    assert T.dispatch_params(takes, store, waiting, stored) == stored  # nothing done yet
    done = json.dumps({"joints": walking_joints(0.0)})
    store.finish_job(takes.frame_at(take["id"], 0)["job_id"], "succeeded", result=done)
    prev = walking_joints(0.0)
    got = T.dispatch_params(takes, store, waiting, stored)
    assert got["fit_start"] == {n: prev[n] for n in JOINT_NAMES}
    assert "fit_start" not in takes.job_params(waiting)  # the stored params stay as sent
    # a start given, the fit off, or a job of no take: as they are
    given = {**stored, "fit_start": walking_joints(0.5)}
    assert T.dispatch_params(takes, store, waiting, given) == given
    assert T.dispatch_params(takes, store, waiting, {"fit": False}) == {"fit": False}
    assert T.dispatch_params(takes, store, "no-such-job", stored) == stored
    # the worker has answered but the result is not stored yet: the manager's copy counts
    add(store, takes, take, 2, status="running")
    third = add(store, takes, take, 3, status="queued")
    answer = json.dumps({"joints": walking_joints(0.1)})
    slot2 = takes.frame_at(take["id"], 2)["job_id"]
    got = T.dispatch_params(takes, store, third, {}, {slot2: answer}.get)
    assert got["fit_start"]["left_ankle"] == walking_joints(0.1)["left_ankle"]
    # ... or only the joints of a result dict (an executor that returns dicts, not JSON)
    joints_only = {slot2: {"joints": walking_joints(0.2)}}.get
    got = T.dispatch_params(takes, store, third, {}, joints_only)
    assert got["fit_start"]["left_ankle"] == walking_joints(0.2)["left_ankle"]


def test_a_replay_gets_the_first_attempts_params(stores):
    # The SDK resends a frame under the same Idempotency-Key when an answer is lost: the
    # job's params must hash as the first time, although the frame before has ended since.
    store, takes = stores
    take = new_take(takes, hold=0)
    add(store, takes, take, 0, status="running")
    first = add(store, takes, take, 1)
    assert "fit_start" not in takes.job_params(first)
    done = json.dumps({"joints": walking_joints(0.0)})
    store.finish_job(takes.frame_at(take["id"], 0)["job_id"], "succeeded", result=done)
    assert "fit_start" in T.frame_params(take, None, T.previous_joints(takes, store, take, 1))[0]
    again, _ = T.frame_job_params(takes, store, take, 1, None)
    assert again == takes.job_params(first)
    # and one sent with a start keeps it
    second = add(store, takes, take, 2)
    assert T.frame_job_params(takes, store, take, 2, None)[0] == takes.job_params(second)


def test_held_lengths_skip_a_frame_the_fit_got_wrong(stores):
    store, takes = stores
    take = new_take(takes, hold=3)
    wrong = walking_joints(1 / FPS)
    wrong["head"] = [0.0, 0.0, 2500.0]  # a head 850 mm above the neck
    add(store, takes, take, 0, energy=10.0, lengths={"neck_head": 210.0})
    add(store, takes, take, 1, joints=wrong, energy=31.0)
    add(store, takes, take, 2, energy=11.0)
    take, _ = state(store, takes, take)
    assert take["segment_lengths"] is None  # two trusted frames of three: wait for one more
    add(store, takes, take, 3, energy=9.5)
    take, _ = state(store, takes, take)
    assert take["segment_lengths_from"] == [0, 2, 3]
    assert take["segment_lengths"]["neck_head"] == pytest.approx(200.0)  # median(210, 200, 200)
    params, held = T.frame_job_params(takes, store, take, 4, None)
    assert held and params["subject"]["segment_lengths"] == take["segment_lengths"]


def test_tracks_flag_and_bridge_a_frame_the_fit_got_wrong(stores):
    store, takes = stores
    take = new_take(takes, hold=0)
    for slot in range(30):
        joints, energy = walking_joints(slot / FPS), 10.0
        if slot == 0:
            joints = swapped(joints, "legs")  # mislabelled, otherwise right
        if slot == 15:  # swapped and 400 mm off: what the fit gave on the real capture
            joints = swapped(joints, "legs")
            joints = {n: [x, y + 400.0 * ("ankle" in n), z] for n, (x, y, z) in joints.items()}
            energy = 24.0
        add(store, takes, take, slot, joints=joints, energy=energy)
    take, frames = state(store, takes, take)
    view = T.tracks_view(take, frames, consistent=True, filtered=True)
    assert [f["slot"] for f in view["frames"] if f["flagged"]] == [15]
    assert view["frames"][15]["flagged"] == "energy" and view["frames"][15]["bridged"]
    assert [f["slot"] for f in view["frames"] if f["swapped"]["legs"]] == [0, 15]
    truth = joint_array(walking_joints(s / FPS) for s in range(30))
    got = joint_array([f["joints"] for f in view["frames"]])
    assert np.linalg.norm(got - truth, axis=2).max() < 25.0
    raw = T.tracks_view(take, frames, consistent=True, filtered=False)
    assert raw["frames"][15]["flagged"] == "energy" and not raw["frames"][15]["bridged"]
    csv = T.export_text(take, frames, "csv", filtered=True, out_units=None, y_up=False)
    assert len(csv.strip().splitlines()) == 31


def test_frames_cached_before_the_fit_column_get_it(tmp_path):
    store = Store(tmp_path)
    # a take table from before frames kept their fit summary
    store.executescript(T.SCHEMA.replace("    fit TEXT,\n", ""))
    assert "fit" not in {r["name"] for r in store.query("PRAGMA table_info(take_frames)")}
    takes = T.TakeStore(store)
    assert "fit" in {r["name"] for r in store.query("PRAGMA table_info(take_frames)")}
    take = new_take(takes, hold=0)
    add(store, takes, take, 0, energy=12.5)
    store.execute("UPDATE take_frames SET joints = '{}', fit = NULL")  # cached, no fit yet
    frames = T.frame_states(takes, store, take)
    assert frames[0]["fit"]["energy"] == 12.5
    assert json.loads(takes.frames(take["id"])[0]["fit"]) == {"energy": 12.5}
    store.close()


def test_fit_start_is_checked():
    joints = walking_joints(0.0)
    p = parse_params({"fit_start": joints})
    np.testing.assert_allclose(p.fit_start["left_knee"], joints["left_knee"])
    assert p.to_dict()["fit_start"] == joints and "fit_start" not in p.extra
    assert parse_params({"fit_start": None}).fit_start is None
    bad = [
        ([1, 2, 3], ["params", "fit_start"]),
        ({**joints, "tail": [0, 0, 0]}, ["params", "fit_start", "tail"]),
        ({k: v for k, v in joints.items() if k != "head"}, ["params", "fit_start"]),
        ({**joints, "head": [0, 0]}, ["params", "fit_start", "head"]),
        ({**joints, "head": [0, float("nan"), 0]}, ["params", "fit_start", "head"]),
        ({**joints, "head": [0, True, 0]}, ["params", "fit_start", "head"]),
    ]
    for value, loc in bad:
        with pytest.raises(InputError) as err:
            parse_params({"fit_start": value})
        assert err.value.loc == loc, value


def test_the_pipeline_hands_fit_start_to_the_fit(monkeypatch):
    from hullskel.worker import pipeline
    from hullskel.worker.rigid import fit as fit_pkg

    seen = {}

    def fake_fit_body(*args, **kw):
        seen.update(kw)
        raise RuntimeError("stop here")  # the pipeline keeps the rigid joints and warns

    monkeypatch.setattr(fit_pkg, "fit_body", fake_fit_body)
    joints = walking_joints(0.0)
    p = parse_params({"fit_start": joints})
    rig = SimpleNamespace(up=np.array([0.0, 0.0, 1.0]))
    out = pipeline.fit_stage(rig, {"a": None}, _Rigid(), p, lambda *a: None, pipeline._Clock(), [])
    assert out == {}
    assert set(seen["extra_starts"]) == {"fit_start"}
    np.testing.assert_allclose(seen["extra_starts"]["fit_start"]["head"], joints["head"])
    seen.clear()
    pipeline.fit_stage(
        rig, {"a": None}, _Rigid(), parse_params({}), lambda *a: None, pipeline._Clock(), []
    )
    assert seen["extra_starts"] is None


class _Rigid:
    joints = walking_joints(0.0)
    height = 1750.0
    segments: dict = {}
    confidence: dict = {}
