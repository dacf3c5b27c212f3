"""``hullskel segment``: frame folders of masks from a video, checked against the shared masks;
and the missing-extra error.  The video tests need the models (tests/video_models.py) and
../shared."""

from __future__ import annotations

import json

import cv2
import numpy as np
from hullskel.service.cli import main
from video_models import DEMO, needs_demo, needs_models, require_models  # noqa: F401


def test_segment_without_the_models_names_the_extra(box_capture, tmp_path, capsys):
    code = main(
        [
            "segment",
            str(tmp_path / "cam01.mp4"),
            "--rig",
            str(box_capture / "rig.json"),
            "--out",
            str(tmp_path / "out"),
            "--models",
            str(tmp_path / "no-models"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "hullskel[video]" in err and "fetch-models" in err
    assert not (tmp_path / "out").exists()


def test_segment_refuses_bad_options(box_capture, tmp_path, capsys):
    base = ["segment", "x.mp4", "--rig", str(box_capture / "rig.json"), "--out", str(tmp_path)]
    assert main([*base, "--threshold", "1.5"]) == 2
    assert main([*base, "--frames", "0"]) == 2
    assert main(["segment", "x.mp4", "--rig", str(tmp_path / "none.json"), "--out", "o"]) == 2
    assert "cannot read rig" in capsys.readouterr().err


@needs_demo
@needs_models
def test_segment_three_frames_of_one_video(tmp_path, capsys):
    """cam01 decodes 1080 wide, calibrated 1088: the masks come out padded to the rig's size,
    in f000..f002/cam01.png, with IoU >= 0.9 against the shared MediaPipe masks."""
    out = tmp_path / "seg"
    code = main(
        [
            "segment",
            str(DEMO / "videos" / "cam01.mp4"),
            "--rig",
            str(DEMO / "silhouettes_mediapipe" / "rig.json"),
            "--out",
            str(out),
            "--frames",
            "3",
            "--overlay",
        ]
    )
    err = capsys.readouterr().err
    assert code == 0, err
    assert "cam01 <- cam01.mp4" in err and "no input for cam02, cam03, cam04" in err
    assert sorted(p.name for p in out.iterdir()) == ["f000", "f001", "f002", "overlay", "rig.json"]
    assert [c["name"] for c in json.loads((out / "rig.json").read_text())["cameras"]] == [
        "cam01",
        "cam02",
        "cam03",
        "cam04",
    ]
    for t in range(3):
        assert sorted(p.name for p in (out / f"f{t:03d}").iterdir()) == [
            "cam01.png",
            "keypoints.json",
        ]
        # the segmentation's landmarks as params.keypoints, for the body fit
        kps = json.loads((out / f"f{t:03d}" / "keypoints.json").read_text())
        assert list(kps) == ["cam01"] and {"left_wrist", "right_knee"} <= set(kps["cam01"])
        assert all(len(v) == 3 and 0 < v[2] <= 1 for v in kps["cam01"].values())
        got = cv2.imread(str(out / f"f{t:03d}" / "cam01.png"), cv2.IMREAD_UNCHANGED)
        assert got.shape == (1920, 1088) and got.dtype == np.uint8
        assert set(np.unique(got)) <= {0, 255}
        ref = cv2.imread(
            str(DEMO / "silhouettes_mediapipe" / f"f{t:03d}" / "cam01.png"), cv2.IMREAD_GRAYSCALE
        )
        a, b = got > 127, ref > 127
        iou = (a & b).sum() / (a | b).sum()
        assert iou >= 0.9, (t, iou)
        assert (out / "overlay" / "cam01" / f"f{t:03d}.jpg").is_file()
