"""The anthropometric priors against the sheet they cite (../shared/design/ANTHROPOMETRY.md)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hullskel.worker.rigid import joints, priors

SHEET = Path(__file__).resolve().parents[3].parent / "shared" / "design" / "ANTHROPOMETRY.md"

#: Sheet row label -> priors key (landmark heights, then lengths and widths).
HEIGHT_ROWS = {
    "top of the head": "top_of_head",
    "eyes": "eyes",
    "chin": "chin",
    "shoulder (acromion)": "shoulder_acromion",
    "chest (nipple)": "chest_nipple",
    "elbow": "elbow",
    "hip (greater trochanter)": "hip_trochanter",
    "wrist": "wrist",
    "knuckles": "knuckles",
    "knee": "knee",
    "ankle": "ankle",
}
LENGTH_ROWS = {
    "head and neck to chin (head height)": ("head_height",),
    "shoulder width (biacromial)": ("shoulder_width",),
    "chest width": ("chest_width",),
    "hip width": ("hip_width",),
    "upper arm (shoulder to elbow)": ("upper_arm",),
    "forearm (elbow to wrist)": ("forearm",),
    "hand": ("hand",),
    "thigh (hip to knee)": ("thigh",),
    "shank (knee to ankle)": ("shank",),
    "foot length / foot height": ("foot_length", "foot_height"),
}


@pytest.fixture(scope="module")
def sheet() -> str:
    if not SHEET.is_file():
        pytest.skip(f"{SHEET} is not there (it sits in ../shared beside the repo)")
    return SHEET.read_text()


def _rows(text: str) -> dict[str, list[float]]:
    out = {}
    for m in re.finditer(r"^\|\s*([^|]+?)\s*\|\s*([0-9.\s/]+?)\s*\|\s*$", text, re.M):
        out[m.group(1)] = [float(x) for x in m.group(2).split("/")]
    return out


def test_every_table_row_is_in_the_priors_with_the_sheets_value(sheet):
    rows = _rows(sheet)
    assert set(HEIGHT_ROWS) | set(LENGTH_ROWS) <= set(rows), "the sheet's rows changed"
    for label, key in HEIGHT_ROWS.items():
        assert priors.LANDMARK_HEIGHTS[key] == pytest.approx(rows[label][0], abs=1e-9), label
    for label, keys in LENGTH_ROWS.items():
        for key, value in zip(keys, rows[label], strict=True):
            assert priors.SHEET_LENGTHS[key] == pytest.approx(value, abs=1e-9), label
    assert len(priors.LANDMARK_HEIGHTS) == len(HEIGHT_ROWS)
    assert len(priors.SHEET_LENGTHS) == sum(len(k) for k in LENGTH_ROWS.values())


def _range(sheet: str, pattern: str) -> tuple[float, float]:
    m = re.search(pattern + r"[^0-9]*?(0\.\d+)\s*-\s*(0\.\d+)\s*H", sheet, re.S)
    assert m, pattern
    return float(m.group(1)), float(m.group(2))


def test_joint_centre_rules_follow_the_sheets_notes(sheet):
    assert _range(sheet, r"head centre") == priors.HEAD_CENTRE_RANGE
    assert _range(sheet, r"shoulder centre") == priors.SHOULDER_CENTRES_RANGE
    assert _range(sheet, r"hip centres") == priors.HIP_CENTRES_RANGE
    lo, hi = priors.HEAD_CENTRE_RANGE
    assert lo <= priors.HEAD_CENTRE_HEIGHT <= hi
    lo, hi = priors.SHOULDER_CENTRES_RANGE
    assert lo <= priors.SHOULDER_CENTRES_APART <= hi
    lo, hi = priors.HIP_CENTRES_RANGE
    assert lo <= priors.HIP_CENTRES_APART <= hi
    m = re.search(r"ankle joint centre is about (0\.\d+) H", sheet)
    assert m and priors.ANKLE_HEIGHT == float(m.group(1))


def test_segment_ratios_are_the_sheets_lengths_between_joint_centres():
    r, h, s = priors.LENGTH_RATIOS, priors.LANDMARK_HEIGHTS, priors.SHEET_LENGTHS
    assert tuple(r) == joints.SEGMENT_NAMES == (
        "torso_neck", "neck_head", "torso_hip", "hip_knee", "knee_ankle",
        "neck_shoulder", "shoulder_elbow", "elbow_wrist",
    )  # fmt: skip
    assert r["hip_knee"] == s["thigh"] and r["knee_ankle"] == s["shank"]
    assert r["shoulder_elbow"] == s["upper_arm"] and r["elbow_wrist"] == s["forearm"]
    assert r["neck_shoulder"] == pytest.approx(0.5 * priors.SHOULDER_CENTRES_APART)
    assert r["neck_head"] == pytest.approx(priors.HEAD_CENTRE_HEIGHT - h["shoulder_acromion"])
    torso = h["hip_trochanter"] + priors.TORSO_ABOVE_HIPS
    assert r["torso_neck"] == pytest.approx(h["shoulder_acromion"] - torso, abs=1e-4)
    assert r["torso_hip"] == pytest.approx(
        (priors.TORSO_ABOVE_HIPS**2 + (0.5 * priors.HIP_CENTRES_APART) ** 2) ** 0.5, abs=1e-4
    )


def test_joints_re_exports_the_priors():
    assert joints.LENGTH_RATIOS is priors.LENGTH_RATIOS
    assert joints.segment_lengths is priors.segment_lengths
    L = joints.segment_lengths(1000.0, {"hip_knee": 300.0, "neck_head": 0, "bogus": 5.0})
    assert L["hip_knee"] == 300.0  # given
    assert L["neck_head"] == pytest.approx(1000.0 * priors.LENGTH_RATIOS["neck_head"])
    assert set(L) == set(priors.LENGTH_RATIOS)
