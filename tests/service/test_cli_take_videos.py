"""``hullskel take --videos``: segment + take + export in one command, against a live server
(``real_server``) on the first frames of the Pose2Sim demo videos; and its refusals.  The
video tests need the models (tests/video_models.py) and ../shared."""

from __future__ import annotations

import json

import httpx
import pytest
from hullskel.service.cli import main
from video_models import DEMO, needs_demo, needs_models, require_models  # noqa: F401


def test_take_videos_refuses_bad_combinations(box_capture, tmp_path, capsys):
    rig = str(box_capture / "rig.json")
    url = ["--url", "http://127.0.0.1:9"]  # nothing is sent: each is refused first
    assert main(["take", *url, "--rig", rig]) == 2
    assert "--videos" in capsys.readouterr().err
    assert main(["take", str(box_capture), "--videos", "cam1.mp4", "--rig", rig, *url]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["take", "--videos", "cam1.mp4", "--rig-id", "rig_x", *url]) == 2
    assert "needs --rig" in capsys.readouterr().err
    assert main(["take", str(box_capture), "--rig", rig, "--offset", "cam1=2", *url]) == 2
    assert "go with --videos" in capsys.readouterr().err


def test_take_videos_without_the_models_names_the_extra(box_capture, tmp_path, capsys):
    code = main(
        ["take", "--videos", str(tmp_path / "cam1.mp4"), "--rig", str(box_capture / "rig.json")]
        + ["--url", "http://127.0.0.1:9", "--models", str(tmp_path / "no-models")]
    )
    err = capsys.readouterr().err
    assert code == 2 and "hullskel[video]" in err and "fetch-models" in err


@needs_demo
@needs_models
@pytest.mark.parametrize("fmt", ["bvh"])
def test_take_videos_on_five_frames_of_the_demo(real_server, tmp_path, capsys, fmt):
    """The four videos against the Pose2Sim TOML (camera int_cam01_img <- cam01.mp4 ...),
    cam02 started 1 frame late (--offset), 5 frames: segmented, sent, exported."""
    out = tmp_path / f"take.{fmt}"
    masks = tmp_path / "masks"
    code = main(
        ["take", "--videos", *(str(DEMO / "videos" / f"cam0{i}.mp4") for i in range(1, 5))]
        + ["--rig", str(DEMO / "Calib_scene_opencv.toml"), "--url", real_server.url]
        + ["--max-frames", "5", "--offset", "cam02=1", "--fps", "60", "--export", str(out)]
        + ["--keep-masks", str(masks)]
    )
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert "int_cam01_img <- cam01.mp4" in cap.err
    view = json.loads(cap.out)
    assert view["counts"]["succeeded"] == 5, view
    # the masks as `hullskel segment` writes them, with the rig in mm under the TOML's names
    assert sorted(p.name for p in masks.iterdir()) == [f"f00{i}" for i in range(5)] + ["rig.json"]
    assert sorted(p.name for p in (masks / "f000").iterdir()) == [
        f"int_cam0{i}_img.png" for i in range(1, 5)
    ] + ["keypoints.json"]  # the landmarks, sent with each frame as params.keypoints
    kps = json.loads((masks / "f000" / "keypoints.json").read_text())
    assert sorted(kps) == [f"int_cam0{i}_img" for i in range(1, 5)]
    # ... and each frame's fit used them (the landmarks reached the jobs' params)
    take = httpx.get(f"{real_server.url}/v1/takes/{view['id']}", timeout=30).json()
    assert len(take["frames"]) == 5
    for fr in take["frames"]:
        r = httpx.get(f"{real_server.url}/v1/jobs/{fr['job_id']}/result", timeout=30)
        assert r.status_code == 200, r.text
        assert r.json()["fit"]["keypoints"] >= 20, (fr["job_id"], r.json()["fit"])
    text = out.read_text()
    assert text.startswith("HIERARCHY") and "MOTION" in text
    assert "Frames: 5" in text
