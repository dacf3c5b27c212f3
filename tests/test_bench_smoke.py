"""The benchmarks still run (tiny sizes): a bench that breaks silently reports nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str, timeout: float = 240) -> str:
    r = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    return r.stdout


def test_throughput_bench_runs(tmp_path):
    out = _run(
        "throughput.py",
        "--clip-frames",
        "2",
        "--mix",
        "1",
        "--frames-dir",
        str(tmp_path / "frames"),
        "--workers",
        "1",
        "--executors",
        "process",
        "--resolution",
        "48",
        "--out",
        str(tmp_path / "t.json"),
    )
    assert "frames/s" in out and "process" in out


def test_accuracy_bench_quick_runs():
    pytest.importorskip("skimage")
    out = _run("accuracy.py", "--quick", "--skeleton", "ours", "--resolution", "64")
    assert "MPJPE mm per group" in out and "rigid stage on ours" in out


def test_take_accuracy_bench_runs(tmp_path):
    if not (ROOT.parent / "shared" / "data").is_dir():
        pytest.skip("the DeepMimic clips sit in ../shared beside the repo")
    out = _run(
        "take_accuracy.py",
        "--split", "dev", "--clips", "crawl", "--family", "generator",
        "--span", "0.5:0.52", "--resolution", "64", "--json", str(tmp_path / "t.json"),
    )  # fmt: skip
    # a take of 2+ frames, scored single and as a take
    assert "| generator | crawl |" in out and "| all | all |" in out, out
    assert "failed" not in out.split("| all | all |")[1], out
    # the default clips: each of the split's hard clips once (its list has clip/time/yaw rows)
    out = _run(
        "take_accuracy.py",
        "--split", "dev", "--family", "generator", "--span", "0.5:0.5", "--resolution", "48",
    )  # fmt: skip
    assert out.count("| generator | crawl |") == 1 and "| generator | roll |" in out, out


def test_the_more_dev_frames_share_no_seed_with_any_split():
    """``accuracy.py --more``: 110 dev frames on seeds of their own (a subject, yaw and noise
    draw per seed: none of the test split's, nor of the dev groups'), dev split only."""
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import accuracy
    finally:
        sys.path.remove(str(ROOT / "bench"))
    more = accuracy.more_frames()
    assert len(more) == 110
    assert {g for g, _ in more} == {"more_noise7", "more_cams4"}
    used = {
        kw["seed"] for split in ("dev", "test") for _, kw in accuracy.frames(False, split=split)
    }
    used |= {
        kw["seed"] for split in ("dev", "test") for _, kw in accuracy.frames(False, True, split)
    }
    assert used and not used & {kw["seed"] for _, kw in more}
    r = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "accuracy.py"), "--more", "--split", "test"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode != 0 and "--split dev" in r.stderr
