"""Takes: hullskel.worker.takes.tracks (left/right consistency, Butterworth, segment lengths) and the
``/v1/takes`` resource against a live server whose job function poses a walking figure."""

from __future__ import annotations

import json
import time

import httpx
import numpy as np
import pytest
from conftest import read_sse, start_fake_server
from hullskel.service.cli import main
from hullskel.worker.io.export import JOINT_NAMES, joint_array
from hullskel.worker.takes.tracks import (
    butterworth_filter,
    consistent_left_right,
    segment_lengths,
)
from take_fakes import swapped, walking_joints

PROBLEM = "application/problem+json"
FPS = 20.0


# --------------------------------------------------------------------------- hullskel.worker.takes.tracks


def walk(n: int, fps: float = FPS) -> np.ndarray:
    return joint_array([walking_joints(i / fps) for i in range(n)])


def test_left_right_swaps_are_undone_legs_and_arms_independently():
    truth = walk(12)
    frames = [walking_joints(i / FPS) for i in range(12)]
    frames[3] = swapped(frames[3], "legs")
    frames[7] = swapped(swapped(frames[7], "legs"), "arms")
    frames[8] = swapped(frames[8], "arms")
    frames[5] = None  # a failed frame: the next one is compared with frame 4
    P = joint_array(frames)
    Q, swaps = consistent_left_right(P)
    ok = np.isfinite(Q).all(axis=(1, 2))
    np.testing.assert_allclose(Q[ok], truth[ok])
    assert swaps[:, 0].nonzero()[0].tolist() == [3, 7]
    assert swaps[:, 1].nonzero()[0].tolist() == [7, 8]
    assert np.isnan(Q[5]).all()


def test_a_mislabelled_first_frame_does_not_mislabel_the_take():
    # Found on the real capture: the body fit got frame 0's arms and legs swapped, and
    # keeping frame 0's labels swapped 86 of 100 frames.  The frames' own majority decides.
    truth = walk(10)
    frames = [walking_joints(i / FPS) for i in range(10)]
    frames[0] = swapped(swapped(frames[0], "legs"), "arms")
    Q, swaps = consistent_left_right(joint_array(frames))
    np.testing.assert_allclose(Q, truth)
    assert swaps[:, 0].nonzero()[0].tolist() == [0] and swaps[:, 1].nonzero()[0].tolist() == [0]
    # ... unless the frames that say otherwise are trusted more
    w = np.full(10, 0.05)
    w[0] = 1.0
    Q, _ = consistent_left_right(joint_array(frames), weights=w)
    np.testing.assert_allclose(Q[0], joint_array(frames)[0])


def test_butterworth_is_zero_phase_and_removes_noise():
    fps, n = 100.0, 300
    t = np.arange(n) / fps
    clean = np.sin(2 * np.pi * 1.0 * t)  # 1 Hz: well inside the 6 Hz pass band
    rng = np.random.default_rng(0)
    noisy = clean + 0.2 * rng.standard_normal(n)
    out = butterworth_filter(noisy[:, None], fps)[:, 0]
    assert np.sqrt(np.mean((out - clean) ** 2)) < 0.35 * np.sqrt(np.mean((noisy - clean) ** 2))
    lags = [np.dot(out[50:-50], np.roll(clean, k)[50:-50]) for k in range(-5, 6)]
    assert int(np.argmax(lags)) - 5 == 0  # no lag
    fast = np.sin(2 * np.pi * 30.0 * t)  # far above the cutoff
    assert np.abs(butterworth_filter(fast[:, None], fps)[50:-50]).max() < 0.01


def test_butterworth_keeps_gaps_and_short_runs():
    x = np.arange(40, dtype=float)[:, None] ** 1.5
    x[10:13] = np.nan
    x[20:37] = np.nan  # leaves a 3-sample run at the end: too short, left as it is
    out = butterworth_filter(x, 30.0)
    assert np.isnan(out[10:13]).all() and np.isnan(out[20:37]).all()
    np.testing.assert_array_equal(out[37:], x[37:])
    assert np.isfinite(out[:10]).all() and np.isfinite(out[13:20]).all()
    with pytest.raises(ValueError):
        butterworth_filter(x, 10.0, cutoff_hz=6.0)  # above Nyquist
    with pytest.raises(ValueError):
        butterworth_filter(x, 30.0, order=3)


def test_segment_lengths_are_medians():
    P = walk(5)
    P[2, JOINT_NAMES.index("head")] += [0, 0, 500.0]  # one bad frame does not move the median
    L = segment_lengths(P)
    assert L["neck_head"] == pytest.approx(200.0)
    assert L["torso_neck"] == pytest.approx(400.0)
    assert L["hip_knee"] == pytest.approx(450.0, abs=20)
    assert set(L) == {
        "torso_neck",
        "neck_head",
        "torso_hip",
        "hip_knee",
        "knee_ankle",
        "neck_shoulder",
        "shoulder_elbow",
        "elbow_wrist",
    }


# --------------------------------------------------------------------------- the resource


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = start_fake_server(
        tmp_path_factory.mktemp("take-server"),
        HULLSKEL_JOB_FN="take_fakes:take_job",
        HULLSKEL_MAX_QUEUE="64",
    )
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def http(server):
    with httpx.Client(base_url=server.url, timeout=60) as c:
        yield c


def files_of(pngs: dict[str, bytes]) -> list:
    return [("silhouette", (f"{n}.png", b, "image/png")) for n, b in pngs.items()]


def post_frame(http, take_id, pngs, index=None, timestamp=None, **fake):
    data = {"params": json.dumps({"take_fake": fake})}
    if index is not None:
        data["index"] = str(index)
    if timestamp is not None:
        data["timestamp"] = str(timestamp)
    return http.post(f"/v1/takes/{take_id}/frames", data=data, files=files_of(pngs))


def wait_take(http, take_id, timeout=30.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        take = http.get(f"/v1/takes/{take_id}").json()
        if take["done"] or time.monotonic() > deadline:
            return take
        time.sleep(0.1)


def test_take_lifecycle_tracks_and_exports(http, rig, pngs, tmp_path):
    r = http.post("/v1/takes", json={"rig": rig, "fps": FPS, "params": {"resolution": 64}})
    assert r.status_code == 201, r.text
    take = r.json()
    tid = take["id"]
    assert r.headers["location"] == f"/v1/takes/{tid}"
    assert take["filter"] == {"type": "butterworth", "cutoff_hz": 6.0, "order": 4}
    assert take["segment_lengths"]["status"] == "estimating"
    # the first three good frames fix the segment lengths; frame 1 fails and is skipped
    for i in range(4):
        r = post_frame(http, tid, pngs, index=i, t=i / FPS, fail=(i == 1))
        assert r.status_code == 202, r.text
        assert r.json()["segment_lengths_held"] is False
    take = wait_take(http, tid)
    assert take["segment_lengths"]["status"] == "held"
    assert take["segment_lengths"]["from_frames"] == [0, 2, 3]
    held = take["segment_lengths"]["values"]
    assert held["neck_head"] == pytest.approx(200.0)
    # later frames run with them; some come in mislabelled, one by timestamp only
    for i in range(4, 12):
        kw = {"index": i} if i != 9 else {"timestamp": i / FPS}
        r = post_frame(http, tid, pngs, t=i / FPS, swap_legs=i in (6, 7), swap_arms=(i == 10), **kw)
        assert r.status_code == 202, r.text
        assert r.json()["segment_lengths_held"] is True
        assert r.json()["slot"] == i
    take = wait_take(http, tid)
    assert take["done"] and take["counts"] == {
        "queued": 0,
        "running": 0,
        "succeeded": 11,
        "failed": 1,
        "cancelled": 0,
    }
    later = [f for f in take["frames"] if f["slot"] >= 4]
    assert all(f["segment_lengths_held"] for f in later)
    res = http.get(f"/v1/jobs/{later[0]['job_id']}/result").json()
    assert res["received_segment_lengths"] == held
    # slot 4 was sent after slot 3 had finished: the fit starts from slot 3's pose too
    slot3 = next(f for f in take["frames"] if f["slot"] == 3)
    prev = http.get(f"/v1/jobs/{slot3['job_id']}/result").json()["joints"]
    assert res["received_fit_start"] == prev

    assert_problem(post_frame(http, tid, pngs, index=3), 409)  # slot taken

    # tracks: unfiltered + consistent equals the truth wherever a frame succeeded
    raw = http.get(f"/v1/takes/{tid}/tracks", params={"filter": "false"}).json()
    assert [f["slot"] for f in raw["frames"]] == list(range(12))
    assert raw["frames"][1]["joints"] is None and raw["frames"][1]["status"] == "failed"
    for f in raw["frames"]:
        if f["joints"]:
            truth = walking_joints(f["slot"] / FPS)
            for name in JOINT_NAMES:
                np.testing.assert_allclose(f["joints"][name], truth[name], atol=1e-6)
    assert [f["slot"] for f in raw["frames"] if f["swapped"]["legs"]] == [6, 7]
    assert [f["slot"] for f in raw["frames"] if f["swapped"]["arms"]] == [10]
    as_is = http.get(
        f"/v1/takes/{tid}/tracks", params={"filter": "false", "consistent": "false"}
    ).json()
    assert as_is["frames"][6]["joints"]["left_ankle"] == walking_joints(6 / FPS)["right_ankle"]
    smooth = http.get(f"/v1/takes/{tid}/tracks").json()
    assert smooth["filter"]["cutoff_hz"] == 6.0
    a = np.array([f["joints"]["left_ankle"] for f in smooth["frames"][2:]])
    b = np.array([f["joints"]["left_ankle"] for f in raw["frames"][2:]])
    assert 0 < np.abs(a - b).max() < 100  # 1 Hz gait at 20 fps: smoothed, not destroyed

    # exports, read back
    csv = http.get(f"/v1/takes/{tid}/export", params={"format": "csv", "filter": "false"})
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    rows = csv.text.strip().splitlines()
    assert len(rows) == 13 and rows[0].startswith("frame,time,torso_x")
    assert rows[2].split(",")[2] == ""  # the failed frame: empty cells
    js = http.get(f"/v1/takes/{tid}/export", params={"format": "json"}).json()
    assert len(js["frames"]) == 12 and js["fps"] == FPS
    trc = http.get(f"/v1/takes/{tid}/export", params={"format": "trc", "y_up": "true"}).text
    assert trc.startswith("PathFileType") and "left_ankle" in trc
    bvh = http.get(f"/v1/takes/{tid}/export", params={"format": "bvh"})
    assert bvh.status_code == 200 and 'filename="' in bvh.headers["content-disposition"]
    assert bvh.text.startswith("HIERARCHY") and "Frames: 12" in bvh.text
    bvhio = pytest.importorskip("bvhio")
    path = tmp_path / "take.bvh"
    path.write_text(bvh.text)
    root = bvhio.readAsHierarchy(str(path))
    names = {j.Name for j, _, _ in root.layout()}
    assert {"torso", "left_ankle", "right_wrist", "head"} <= names
    assert_problem(http.get(f"/v1/takes/{tid}/export", params={"format": "fbx"}), 422)

    # the CLI fetches the same export
    out = tmp_path / "cli.csv"
    assert (
        main(
            [
                "export",
                "--url",
                http.base_url.__str__(),
                "--take",
                tid,
                "--out",
                str(out),
                "--no-filter",
            ]
        )
        == 0
    )
    assert out.read_text() == csv.text


def assert_problem(r: httpx.Response, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    return r.json()


def test_frames_sent_at_once_start_from_the_frame_before(http, rig, pngs):
    # A rig that streams: every frame is sent before the first is done (one worker), so
    # none finds its previous frame done when it is sent; each gets it when dispatched.
    tid = http.post("/v1/takes", json={"rig": rig, "fps": FPS}).json()["id"]
    for i in range(4):
        r = post_frame(http, tid, pngs, index=i, t=i / FPS, sleep=0.3)
        assert r.status_code == 202, r.text
    take = wait_take(http, tid)
    assert take["counts"]["succeeded"] == 4, take
    by_slot = {f["slot"]: f["job_id"] for f in take["frames"]}
    results = [http.get(f"/v1/jobs/{by_slot[i]}/result").json() for i in range(4)]
    assert results[0]["received_fit_start"] is None
    for i in (1, 2, 3):
        assert results[i]["received_fit_start"] == results[i - 1]["joints"], i
    # the stored params are as sent (no start: nothing was done then)
    job = http.get(f"/v1/jobs/{by_slot[3]}").json()
    assert "fit_start" not in (job.get("params") or {})


def test_take_errors(http, rig, pngs):
    assert_problem(http.get("/v1/takes/take_nope"), 404)
    assert_problem(
        http.post("/v1/takes/take_nope/frames", data={"index": "0"}, files=files_of(pngs)), 404
    )
    assert_problem(
        http.post("/v1/takes", content=b"fps=3", headers={"content-type": "text/plain"}), 415
    )
    body = assert_problem(
        http.post("/v1/takes", json={"rig": rig, "fps": 10, "filter": {"cutoff_hz": 6}}), 422
    )
    assert body["errors"][0]["loc"] == ["filter", "cutoff_hz"]
    body = assert_problem(http.post("/v1/takes", json={"rig_id": "rig_nope"}), 422)
    assert body["errors"][0]["loc"] == ["rig_id"]
    body = assert_problem(http.post("/v1/takes", json={"rig": rig, "fps": -1, "colour": 1}), 422)
    assert {tuple(e["loc"]) for e in body["errors"]} == {("fps",), ("colour",)}
    take = http.post("/v1/takes", json={"rig": rig, "filter": False}).json()
    assert take["filter"] is None
    assert_problem(http.get(f"/v1/takes/{take['id']}/export"), 409)  # nothing yet
    r = http.post(f"/v1/takes/{take['id']}/frames", data={"index": "x"}, files=files_of(pngs))
    assert assert_problem(r, 422)["errors"][0]["loc"] == ["index"]
    r = http.post(
        f"/v1/takes/{take['id']}/frames",
        data={"index": "0", "rig_id": "rig_x"},
        files=files_of(pngs),
    )
    assert_problem(r, 422)
    r = http.post(
        f"/v1/takes/{take['id']}/frames",
        data={"index": "0"},
        files=files_of({"cam1": pngs["cam1"]}),
    )
    assert ["silhouettes", "cam2"] in [e["loc"] for e in assert_problem(r, 422)["errors"]]
    # JSON frames, with no index: the next slot
    import base64

    sils = {n: base64.b64encode(b).decode() for n, b in pngs.items()}
    for _ in range(2):
        r = http.post(f"/v1/takes/{take['id']}/frames", json={"silhouettes": sils})
        assert r.status_code == 202, r.text
    assert [f["slot"] for f in wait_take(http, take["id"])["frames"]] == [0, 1]
    assert http.delete(f"/v1/takes/{take['id']}").status_code == 204
    assert_problem(http.get(f"/v1/takes/{take['id']}"), 404)


def test_cli_take_shows_progress_and_exports(server, rig, pngs, tmp_path, capsys):
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    folders = []
    for i in range(4):
        d = tmp_path / f"f{i:03d}"
        d.mkdir()
        for name, data in pngs.items():
            (d / f"{name}.png").write_bytes(data)
        folders.append(str(d))
    out = tmp_path / "walk.json"
    code = main(
        [
            "take",
            "--url",
            server.url,
            "--rig",
            str(tmp_path / "rig.json"),
            "--fps",
            "25",
            "--export",
            str(out),
            *folders,
        ]
    )
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert "done [" in cap.err and "4/4" in cap.err
    assert json.loads(cap.out)["counts"]["succeeded"] == 4
    assert len(json.loads(out.read_text())["frames"]) == 4


def test_takes_belong_to_their_tenant(rig, pngs, tmp_path_factory):
    srv = start_fake_server(
        tmp_path_factory.mktemp("take-tenants"),
        HULLSKEL_JOB_FN="take_fakes:take_job",
        HULLSKEL_API_KEYS="key-alice,key-bob",
    )
    try:
        alice = httpx.Client(
            base_url=srv.url, timeout=30, headers={"Authorization": "Bearer key-alice"}
        )
        bob = httpx.Client(base_url=srv.url, timeout=30, headers={"X-API-Key": "key-bob"})
        with alice, bob:
            assert_problem(httpx.post(f"{srv.url}/v1/takes", json={"rig": rig}), 401)
            rig_id = alice.post("/v1/rigs", json=rig).json()["id"]
            assert_problem(bob.post("/v1/takes", json={"rig_id": rig_id}), 422)  # not bob's rig
            tid = alice.post("/v1/takes", json={"rig_id": rig_id}).json()["id"]
            r = post_frame(alice, tid, pngs, index=0)
            assert r.status_code == 202, r.text
            assert alice.get(f"/v1/jobs/{r.json()['id']}").status_code == 200
            for path in ("", "/tracks", "/export"):
                assert_problem(bob.get(f"/v1/takes/{tid}{path}"), 404)
            assert_problem(post_frame(bob, tid, pngs, index=1), 404)
            assert_problem(bob.get(f"/v1/jobs/{r.json()['id']}"), 404)
            assert_problem(bob.delete(f"/v1/takes/{tid}"), 404)
            assert wait_take(alice, tid)["counts"]["succeeded"] == 1
    finally:
        srv.stop()


def test_sdk_takes_sync_and_async(server, rig, pngs):
    """The SDK's take methods, typed, against the live server (sync, then async)."""
    import asyncio

    from hullskel.service.client import AsyncClient, Client, NotFound, WaitTimeout
    from hullskel.service.models import Take, TakeFrame, Tracks

    with Client(server.url, timeout=60) as hs:
        take = hs.create_take(
            rig=rig, fps=FPS, params={"resolution": 64}, filter=False, hold_segment_lengths=0
        )
        assert isinstance(take, Take) and take.fps == FPS and take.filter is None
        assert take.segment_lengths.status == "off"
        frames = [
            hs.add_frame(
                take.id,
                silhouettes=pngs,
                index=i,
                params={"take_fake": {"t": i / FPS, "swap_legs": i == 2}},
            )
            for i in range(4)
        ]
        assert all(isinstance(f, TakeFrame) for f in frames)
        assert [f.slot for f in frames] == [0, 1, 2, 3] and frames[0].take_id == take.id
        by_time = hs.add_frame(
            take.id,
            silhouettes=pngs,
            timestamp=6 / FPS,
            params={"take_fake": {"t": 6 / FPS}},
            idempotency_key="f6",
        )
        again = hs.add_frame(
            take.id,
            silhouettes=pngs,
            timestamp=6 / FPS,
            params={"take_fake": {"t": 6 / FPS}},
            idempotency_key="f6",
        )
        assert by_time.slot == 6 and by_time.timestamp == pytest.approx(6 / FPS)
        assert again.id == by_time.id  # a retried frame: the same job
        done = hs.wait_take(take.id, timeout=30)
        assert done.done and done.counts["succeeded"] == 5 and len(done.frames) == 5
        tracks = hs.tracks(take.id)
        assert isinstance(tracks, Tracks) and [f.slot for f in tracks.frames] == list(range(7))
        assert tracks.frames[5].status == "missing" and tracks.frames[5].joints is None
        assert tracks.frames[2].swapped["legs"] and not tracks.frames[1].swapped["legs"]
        truth = walking_joints(2 / FPS)
        np.testing.assert_allclose(
            tracks.frames[2].joints["left_ankle"], truth["left_ankle"], atol=1e-6
        )  # the swap undone
        assert hs.export_take(take.id, "csv").splitlines()[0].startswith("frame,time,torso_x")
        assert "Frames: 7" in hs.export_take(take.id, "bvh", out_units="m")
        slow = hs.create_take(rig=rig, fps=FPS)
        hs.add_frame(
            slow.id, silhouettes=pngs, index=0, params={"take_fake": {"t": 0.0, "sleep": 2.0}}
        )
        with pytest.raises(WaitTimeout, match=f"take {slow.id} not done"):
            hs.wait_take(slow.id, timeout=0.3, poll=0.1)
        hs.delete_take(take.id)
        with pytest.raises(NotFound):
            hs.get_take(take.id)

    async def run() -> None:
        async with AsyncClient(server.url, timeout=60) as ahs:
            t = await ahs.create_take(rig=rig, fps=FPS, filter={"cutoff_hz": 5.0})
            assert t.filter["cutoff_hz"] == 5.0
            f = await ahs.add_frame(t.id, silhouettes=pngs, params={"take_fake": {"t": 0.0}})
            assert f.slot == 0
            d = await ahs.wait_take(t.id, timeout=30)
            assert d.counts["succeeded"] == 1
            tr = await ahs.tracks(t.id, filter=False)
            assert tr.frames[0].joints is not None
            assert (await ahs.export_take(t.id, "json")).startswith("{")
            await ahs.delete_take(t.id)
            with pytest.raises(NotFound):
                await ahs.get_take(t.id)

    asyncio.run(run())


def test_take_events_stream_frames_as_they_end(http, rig, pngs):
    tid = http.post("/v1/takes", json={"rig": rig, "fps": FPS}).json()["id"]
    for i in range(3):
        assert (
            post_frame(http, tid, pngs, index=i, t=i / FPS, sleep=0.5, fail=(i == 1)).status_code
            == 202
        )
    r, events = read_sse(http, f"/v1/takes/{tid}/events?until_done=true", timeout=30)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
    frames = [e["data"] for e in events if e["event"] == "frame"]
    assert sorted(f["slot"] for f in frames) == [0, 1, 2]
    assert {f["slot"]: f["status"] for f in frames} == {0: "succeeded", 1: "failed", 2: "succeeded"}
    takes = [e["data"] for e in events if e["event"] == "take"]
    assert takes[0]["frame_count"] == 3 and not takes[0]["done"]  # it starts before they end
    assert takes[-1]["done"] and takes[-1]["counts"]["succeeded"] == 2
    assert [int(e["id"]) for e in events] == list(range(1, len(events) + 1))
    r, events = read_sse(
        http, f"/v1/takes/{tid}/events?timeout=0.6", timeout=30
    )  # replay, then time out
    assert len([e for e in events if e["event"] == "frame"]) == 3 and events[-1]["event"] == "take"
    assert read_sse(http, "/v1/takes/take_nope/events")[0].status_code == 404


def test_sdk_iterates_take_events(server, rig, pngs):
    from hullskel.service.client import Client

    with Client(server.url) as hs:
        take = hs.create_take(rig=rig, fps=FPS)
        for i in range(2):
            hs.add_frame(
                take.id,
                silhouettes=pngs,
                index=i,
                params={"take_fake": {"t": i / FPS, "sleep": 0.3}},
            )
        events = list(hs.take_events(take.id, until_done=True, timeout=30))
    frames = [e["data"] for e in events if e["event"] == "frame"]
    assert sorted(f["slot"] for f in frames) == [0, 1]
    assert events[-1]["event"] == "take" and events[-1]["data"]["done"]


def test_frame_joints_are_parsed_only_when_asked_for():
    from hullskel.service.takes import _Frame

    fr = _Frame(slot=3, joints_json='{"torso": [1.0, 2.0, 3.0]}')
    assert "joints" not in fr  # nothing parsed yet
    assert fr["joints"] == {"torso": [1.0, 2.0, 3.0]} and "joints" in fr  # parsed once, kept
    assert _Frame(slot=4, joints_json=None)["joints"] is None
    assert _Frame(slot=5, joints_json='{"a": [NaN, 0, 0]}')["joints"]["a"][1] == 0  # json fallback
    with pytest.raises(KeyError):
        _Frame(slot=6)["status"]
