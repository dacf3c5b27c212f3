"""``hullskel run | serve | submit``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import pipeline_available
from hullskel.service.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_submit_waits_and_writes_the_result(fake_server, box_capture, tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"fake": {"sleep": 0.2}}))
    out = tmp_path / "out" / "result.json"
    code = main(
        [
            "submit",
            "--url",
            fake_server.url,
            "--rig",
            str(box_capture / "rig.json"),
            "--silhouettes",
            str(box_capture),
            "--params",
            str(params),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert json.loads(out.read_text())["joints"]["torso"] == [0.0, 0.0, 900.0]


def test_submit_without_wait_prints_the_job(fake_server, box_capture, capsys):
    code = main(
        [
            "submit",
            "--url",
            fake_server.url,
            "--rig",
            str(box_capture / "rig.json"),
            "--silhouettes",
            str(box_capture),
        ]
    )
    assert code == 0
    assert json.loads(capsys.readouterr().out)["status"] in ("queued", "running", "succeeded")


def test_submit_errors(fake_server, box_capture, tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"resolution": 2}))
    code = main(
        [
            "submit",
            "--url",
            fake_server.url,
            "--rig",
            str(box_capture / "rig.json"),
            "--silhouettes",
            str(box_capture),
            "--params",
            str(params),
            "--wait",
        ]
    )
    assert code == 2 and "params.resolution" in capsys.readouterr().err
    params.write_text(json.dumps({"fake": {"fail": "pipeline"}}))
    code = main(
        [
            "submit",
            "--url",
            fake_server.url,
            "--rig",
            str(box_capture / "rig.json"),
            "--silhouettes",
            str(box_capture),
            "--params",
            str(params),
            "--wait",
        ]
    )
    assert code == 1 and "no body" in capsys.readouterr().err
    assert main(["submit", "--rig", str(tmp_path / "missing.json"), "--silhouettes", "."]) == 2


def test_run_rejects_bad_input(box_capture, tmp_path, capsys):
    rig = json.loads((box_capture / "rig.json").read_text())
    rig["cameras"][0]["K"] = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
    bad = tmp_path / "rig.json"
    bad.write_text(json.dumps(rig))
    code = main(
        [
            "run",
            "--rig",
            str(bad),
            "--silhouettes",
            str(box_capture),
            "--out",
            str(tmp_path / "r.json"),
        ]
    )
    assert code == 2 and "K" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()


def test_run_reads_the_folders_keypoints(box_capture, tmp_path, capsys):
    # `hullskel segment` writes fNNN/keypoints.json beside the masks: run takes it as
    # params.keypoints (here a malformed one, so the job says where it read it)
    folder = tmp_path / "frame"
    folder.mkdir()
    for png in box_capture.glob("*.png"):
        (folder / png.name).write_bytes(png.read_bytes())
    (folder / "keypoints.json").write_text(json.dumps({"cam1": {"head": [1, 2]}}))
    args = ["run", "--rig", str(box_capture / "rig.json"), "--silhouettes", str(folder)]
    code = main([*args, "--out", str(tmp_path / "r.json")])
    assert code == 2 and "params.keypoints" in capsys.readouterr().err
    # a camera the rig lacks is refused here as the service refuses it
    (folder / "keypoints.json").write_text(json.dumps({"nocam": {"head": [1, 2, 0.5]}}))
    code = main([*args, "--out", str(tmp_path / "r.json")])
    assert code == 2 and "no camera named 'nocam'" in capsys.readouterr().err


@pytest.mark.skipif(not pipeline_available(), reason="numerical pipeline not complete yet")
def test_run_carves_the_box_capture(box_capture, tmp_path):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"kind": "carve", "resolution": 32}))
    out, vol = tmp_path / "result.json", tmp_path / "vol.npz"
    code = main(
        [
            "run",
            "--rig",
            str(box_capture / "rig.json"),
            "--silhouettes",
            str(box_capture),
            "--params",
            str(params),
            "--out",
            str(out),
            "--volume",
            str(vol),
            "-q",
        ]
    )
    assert code == 0
    result = json.loads(out.read_text())
    assert result["volume"]["occupied_voxels"] > 0
    with np.load(vol) as z:
        assert (
            z["occupancy"].dtype == bool
            and z["occupancy"].sum() == result["volume"]["occupied_voxels"]
        )
        # the box spans z 0..1700 mm: the carved volume must too, roughly
        top = z["origin"][2] + z["voxel_size"] * (z["occupancy"].shape[0] - 1)
        assert z["origin"][2] < 300 and top > 1400


def test_run_full_job_on_the_bundled_sample(tmp_path):
    """The whole pipeline in-process: 15 joints near the truth, the skeleton graph, the volume."""
    sample = ROOT / "worker" / "data" / "sample"
    out, vol = tmp_path / "result.json", tmp_path / "vol.npz"
    code = main(
        [
            "run",
            "--rig",
            str(sample / "rig.json"),
            "--silhouettes",
            str(sample),
            "--out",
            str(out),
            "--volume",
            str(vol),
            "-q",
        ]
    )
    assert code == 0
    result = json.loads(out.read_text())
    truth = json.loads((sample / "truth.json").read_text())["joints"]
    assert sorted(result["joints"]) == sorted(truth)
    errors = [np.linalg.norm(np.subtract(result["joints"][n], truth[n])) for n in truth]
    assert np.mean(errors) < 90.0  # mm; the bench reports the real figures
    graph = result["curve_skeleton_graph"]
    assert len(graph["edges"]) == len(result["curve_skeleton"]) > 0
    nodes = np.array(graph["nodes"])
    for (a, b), line in zip(graph["edges"], result["curve_skeleton"], strict=True):
        # each polyline runs from its edge's first node to its second
        np.testing.assert_allclose(line[0], nodes[a], atol=1e-6)
        np.testing.assert_allclose(line[-1], nodes[b], atol=1e-6)
    with np.load(vol) as z:
        assert z["occupancy"].sum() == result["volume"]["occupied_voxels"]


def test_console_script_help():
    r = subprocess.run(
        [sys.executable, "-m", "hullskel.service.cli", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and all(c in r.stdout for c in ("run", "serve", "submit"))


def test_skeleton_job_from_a_carve_jobs_volume():
    """kind=carve gives the volume; kind=skeleton on it gives the same curve skeleton."""
    from hullskel.worker.pipeline import run_job

    sample = ROOT / "worker" / "data" / "sample"
    rig = json.loads((sample / "rig.json").read_text())
    pngs = {p.stem: p.read_bytes() for p in sample.glob("cam*.png")}
    carve = run_job({"kind": "carve", "rig": rig, "silhouettes": pngs, "params": {"kind": "carve"}})
    full = run_job({"rig": rig, "silhouettes": pngs, "params": {}})
    skel = run_job({"rig": rig, "volume": carve["volume_npz"], "params": {"kind": "skeleton"}})
    assert "joints" not in skel and skel["volume"] == {**carve["volume"], "removed_voxels": 0}
    assert skel["curve_skeleton"] == full["curve_skeleton"]


def test_the_rig_command_lists_the_calibration_readers_formats():
    from hullskel.service.cli.rig import CALIBRATION_FORMATS
    from hullskel.worker.io.calibration import FORMATS

    assert CALIBRATION_FORMATS == FORMATS
