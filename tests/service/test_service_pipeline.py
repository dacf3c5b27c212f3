"""End to end with the real pipeline: a live service, spawned workers, the sample capture."""

from __future__ import annotations

import importlib.util
import io
import json
from pathlib import Path

import numpy as np
import pytest
from hullskel.service.client import Client

SAMPLE = Path(__file__).resolve().parents[2] / "worker" / "data" / "sample"


def full_pipeline_available() -> bool:
    """Every stage module ``hullskel.worker.pipeline`` imports is there."""
    return all(
        importlib.util.find_spec(m) is not None
        for m in (
            "hullskel.worker.hull.carve",
            "hullskel.worker.curve.field",
            "hullskel.worker.curve.critical",
            "hullskel.worker.curve.streamlines",
            "hullskel.worker.rigid.skeleton",
        )
    )


def test_carve_job_and_volume(real_server, box_capture):
    with Client(real_server.url) as hs:
        job = hs.submit_capture(box_capture, kind="carve", params={"resolution": 32})
        done = hs.wait(job.id, timeout=300)
        assert done.status == "succeeded", done.error
        assert done.worker and done.result.volume.occupied_voxels > 0
        with np.load(io.BytesIO(hs.volume(job.id))) as z:
            assert int(z["occupancy"].sum()) == done.result.volume.occupied_voxels
            assert np.allclose(z["origin"], done.result.volume.origin)


def test_silhouettes_that_do_not_intersect_fail_cleanly(real_server, box_capture, rig):
    with Client(real_server.url) as hs:
        blank = {c["name"]: np.zeros((c["height"], c["width"]), bool) for c in rig["cameras"]}
        blank["cam1"][10:20, 10:20] = True  # something, nowhere near the others
        job = hs.wait(hs.submit(rig=rig, silhouettes=blank, kind="carve").id, timeout=300)
        assert job.status == "failed" and job.error.status in (422, 500)
        assert hs.ready()


@pytest.mark.skipif(not full_pipeline_available(), reason="full pipeline not wired yet")
def test_full_job_on_the_sample_capture(real_server, tmp_path):
    if not (SAMPLE / "rig.json").is_file():
        pytest.skip("no bundled sample capture")
    with Client(real_server.url) as hs:
        job = hs.wait(hs.submit_capture(SAMPLE).id, timeout=300)
        assert job.status == "succeeded", job.error
        result = hs.result(job.id)
    assert len(result.joints) == 15 and len(result.bones) == 14
    truth = json.loads((SAMPLE / "truth.json").read_text())["joints"]
    errs = [np.linalg.norm(np.subtract(result.joints[n], truth[n])) for n in truth]
    # 9.9 mm mean, 32.5 mm worst joint (the torso) on 2026-12-18 with the body fit (8.6 / 18.7
    # on 2026-12-17, before the measured lengths); the rigid stage alone
    # gives 21.2 / 41.1 mm, so this fails if the fit stops working: a margin, not a tuned bound.
    assert len(errs) == 15 and np.mean(errs) < 15.0 and max(errs) < 40.0, errs
