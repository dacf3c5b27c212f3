"""``params.keypoints`` through the API: bad shapes and unknown cameras are 422s naming the
field; a job with keypoints runs (the fit's keypoint term, worker/rigid/fit/keypoints.py)."""

from __future__ import annotations

import json

import pytest
from app_clients import done, problem, thread_app_client
from service_fakes import box_rig, box_silhouettes

RIG = box_rig()
PNGS = box_silhouettes(RIG)
CAM = RIG["cameras"][0]["name"]


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with thread_app_client(
        tmp_path_factory.mktemp("keypoints"), "hullskel.worker.pipeline:run_job"
    ) as c:
        yield c


def post(client, keypoints):
    files = [("silhouette", (f"{n}.png", b, "image/png")) for n, b in PNGS.items()]
    params = {"resolution": 32, "keypoints": keypoints}
    return client.post(
        "/v1/jobs", data={"rig": json.dumps(RIG), "params": json.dumps(params)}, files=files
    )


@pytest.mark.parametrize(
    ("keypoints", "loc", "words"),
    [
        ([[1, 2, 0.5]], ["params", "keypoints"], ("JSON object",)),
        ({CAM: [[1, 2, 0.5]]}, ["params", "keypoints", CAM], ("joint name",)),
        ({CAM: {"nose": [1, 2, 0.5]}}, ["params", "keypoints", CAM, "nose"], ("unknown joint",)),
        ({CAM: {"head": [1, 2]}}, ["params", "keypoints", CAM, "head"], ("3 finite",)),
        ({CAM: {"head": [1, 2, 7]}}, ["params", "keypoints", CAM, "head"], ("0..1",)),
        ({"camX": {"head": [1, 2, 0.5]}}, ["params", "keypoints", "camX"], ("no camera",)),
    ],
)
def test_bad_keypoints_are_422_naming_the_field(client, keypoints, loc, words):
    problem(post(client, keypoints), 422, *words, loc=loc)


def test_a_job_with_keypoints_runs(client):
    r = post(client, {CAM: {"head": [10.0, 12.0, 0.5], "left_knee": [30.0, 40.0, 1.0]}})
    assert r.status_code == 202, r.text
    job = done(client, r.json()["id"])
    assert job["status"] == "succeeded", job
    assert job["result"]["fit"]["hypothesis"]  # the fit ran, with the keypoint term
