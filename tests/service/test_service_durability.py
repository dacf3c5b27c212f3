"""Crash safety: SIGKILL the server with jobs queued and running; a restart finishes them all."""

from __future__ import annotations

import json
import signal
import time

import httpx
from conftest import start_fake_server


def test_sigkill_restart_loses_no_job(tmp_path, rig, pngs):
    data_dir = tmp_path / "data"
    files = [("silhouette", (f"{n}.png", b, "image/png")) for n, b in pngs.items()]
    params = json.dumps({"fake": {"sleep": 1.5}})
    server = start_fake_server(data_dir)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            ids = [
                http.post(
                    "/v1/jobs", data={"rig": json.dumps(rig), "params": params}, files=files
                ).json()["id"]
                for _ in range(3)
            ]
            deadline = time.monotonic() + 10
            while http.get(f"/v1/jobs/{ids[0]}").json()["status"] != "running":
                assert time.monotonic() < deadline
                time.sleep(0.05)
            states = [http.get(f"/v1/jobs/{i}").json()["status"] for i in ids]
            assert states == ["running", "queued", "queued"]
        server.kill()
    finally:
        server.stop()
    assert any((data_dir / "inputs").iterdir())  # uploads kept while their jobs are pending

    server = start_fake_server(data_dir)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            for job_id in ids:
                job = http.get(f"/v1/jobs/{job_id}", params={"wait": 20}).json()
                assert job["status"] == "succeeded", job
            listed = {j["id"] for j in http.get("/v1/jobs", params={"limit": 100}).json()["jobs"]}
            assert set(ids) <= listed
        assert not any((data_dir / "inputs").iterdir())  # and dropped once they ended
    finally:
        server.stop()


#: uvicorn re-raises the SIGTERM it handled once it has shut down (a container's PID 1
#: ignores that and exits 0): either code means an orderly exit, not a kill by the test.
ENDED_BY_ITSELF = (0, -signal.SIGTERM)


def _submit_gated(http: httpx.Client, rig: dict, pngs: dict, gate) -> str:
    files = [("silhouette", (f"{n}.png", b, "image/png")) for n, b in pngs.items()]
    params = json.dumps({"fake": {"gate": str(gate)}})
    r = http.post("/v1/jobs", data={"rig": json.dumps(rig), "params": params}, files=files)
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _sigterm_with_one_running(server, rig, pngs, gate) -> tuple[str, str]:
    """Two gated jobs on one worker (one running, one queued), then SIGTERM."""
    with httpx.Client(base_url=server.url, timeout=30) as http:
        ids = [_submit_gated(http, rig, pngs, gate) for _ in range(2)]
        deadline = time.monotonic() + 20
        while http.get(f"/v1/jobs/{ids[0]}").json()["status"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert http.get(f"/v1/jobs/{ids[1]}").json()["status"] == "queued"
    server.proc.send_signal(signal.SIGTERM)
    return ids[0], ids[1]


def _after_restart(data_dir, ids) -> list[dict]:
    server = start_fake_server(data_dir)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            return [http.get(f"/v1/jobs/{i}", params={"wait": 20}).json() for i in ids]
    finally:
        server.stop()


def test_sigterm_lets_the_running_job_finish(tmp_path, rig, pngs):
    """SIGTERM drains: no new dispatch, the running job finishes and is stored (one attempt),
    the server then exits 0 by itself; the queued job waits for the next start."""
    data_dir, gate = tmp_path / "data", tmp_path / "gate"
    server = start_fake_server(data_dir, HULLSKEL_DRAIN_S="60")
    try:
        running, queued = _sigterm_with_one_running(server, rig, pngs, gate)
        time.sleep(1.0)
        assert server.proc.poll() is None, "exited without waiting for the running job"
        gate.touch()  # the held job may finish now
        assert server.proc.wait(timeout=30) in ENDED_BY_ITSELF
        log = server.log_tail(20000)
        assert "draining: 1 running jobs" in log and "drained" in log, log
    finally:
        server.stop()
    first, second = _after_restart(data_dir, [running, queued])
    assert first["status"] == "succeeded" and first["attempts"] == 1, first  # not run again
    assert second["status"] == "succeeded" and second["attempts"] == 1, second


def test_sigterm_drain_is_bounded(tmp_path, rig, pngs):
    """A job that outlasts ``drain_s`` is stopped with the workers and rerun at the next start."""
    data_dir, gate = tmp_path / "data", tmp_path / "gate"
    server = start_fake_server(data_dir, HULLSKEL_DRAIN_S="1")
    try:
        running, queued = _sigterm_with_one_running(server, rig, pngs, gate)
        # the gate never opened: the drain gave up
        assert server.proc.wait(timeout=30) in ENDED_BY_ITSELF
        assert "still running: they run again at the next start" in server.log_tail(20000)
    finally:
        server.stop()
    gate.touch()
    first, second = _after_restart(data_dir, [running, queued])
    assert first["status"] == "succeeded" and first["attempts"] == 2, first
    assert second["status"] == "succeeded" and second["attempts"] == 1, second
