"""Jobs with camera images instead of silhouettes (``image`` parts, ``params.segmentation``):
hostile images refused at submit from their headers, the missing video extra named, and one
Pose2Sim frame through the API (the person segmented in the worker) against the same job on
the shared masks.  In-process service, real pipeline (thread executor)."""

from __future__ import annotations

import base64
import json
import struct
import sys

import cv2
import numpy as np
import pytest
from app_clients import done, problem, thread_app_client
from hullskel.worker.takes import image_input
from service_fakes import box_rig, box_silhouettes
from video_models import DEMO, needs_demo, needs_models, require_models  # noqa: F401

RIG = box_rig()
PNGS = box_silhouettes(RIG)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with thread_app_client(
        tmp_path_factory.mktemp("image-jobs"),
        "hullskel.worker.pipeline:run_job",
        max_body_bytes=16 * 1024 * 1024,
        max_queue=16,
    ) as c:
        yield c
        assert c.get("/readyz").status_code == 200


@pytest.fixture
def extra_present(monkeypatch):
    """The header checks, whether or not this machine has the video extra."""
    monkeypatch.setattr(image_input, "video_extra_problem", lambda: None)


def jpeg(w: int, h: int, value: int = 128) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((h, w, 3), value, np.uint8))
    assert ok
    return buf.tobytes()


def jpeg_header_only(w: int, h: int, sof: int = 0xC0, precision: int = 8) -> bytes:
    """SOI, an APP0 and a frame header claiming w x h: a 'bomb' of a few bytes."""
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\0\x01\x01\0\0\x01\0\x01\0\0"
    sof_seg = bytes([0xFF, sof]) + struct.pack(">HBHHB", 17, precision, h, w, 3)
    sof_seg += b"\x01\x22\x00\x02\x11\x01\x03\x11\x01"
    return b"\xff\xd8" + app0 + sof_seg + b"\xff\xd9"


def camera_jpegs(rig=RIG) -> dict[str, bytes]:
    return {c["name"]: jpeg(c["width"], c["height"]) for c in rig["cameras"]}


def post(client, images=None, rig=RIG, params=None, files=None):
    files = (
        files
        if files is not None
        else [("image", (f"{n}.jpg", b, "image/jpeg")) for n, b in (images or {}).items()]
    )
    params = params if params is not None else {"resolution": 32}
    data = {"rig": json.dumps(rig), "params": json.dumps(params)}
    return client.post("/v1/jobs", data=data, files=files)


# --------------------------------------------------------------------------- headers


def test_image_headers_are_read_without_decoding():
    assert image_input.image_size(jpeg(33, 17)) == ("jpeg", 33, 17)
    assert image_input.image_size(PNGS["cam1"]) == ("png", 160, 120)
    assert image_input.image_size(jpeg_header_only(60000, 60000)) == ("jpeg", 60000, 60000)
    for bad, words in (
        (b"", "empty"),
        (b"hello world", "not a JPEG or PNG"),
        (b"\xff\xd8\xff\xe0\x00", "truncated"),
        (b"\xff\xd8\xff\xe0\xff\xff" + b"\0" * 10, "runs past"),
        (b"\xff\xd8\xff\xda\x00\x02", "no frame header"),
        (jpeg_header_only(10, 10, sof=0xC3), "lossless"),
        (jpeg_header_only(10, 10, precision=12), "12-bit"),
        (jpeg_header_only(10, 0), "height 0"),
        (PNGS["cam1"][:20], "PNG"),
    ):
        with pytest.raises(image_input.ImageError, match=words):
            image_input.image_size(bad)


def test_segmentation_params_are_checked():
    parse = image_input.parse_segmentation
    assert parse(None) is None and parse(False) is None and parse(True) == {}
    assert parse({"threshold": 0.4, "raw": True}) == {"threshold": 0.4, "raw": True}
    assert parse({"keypoints": False}) == {"keypoints": False}
    bad_ones = ({"threshold": 1.5}, {"threshold": float("nan")}, {"threshold": True}, {"x": 1})
    for bad in (*bad_ones, {"keypoints": 1}):
        with pytest.raises(image_input.InputError):
            parse(bad)
    with pytest.raises(image_input.InputError):
        parse("yes")


# --------------------------------------------------------------------------- hostile images


def test_hostile_images_are_422_at_submit(client, extra_present, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("a refused upload was decoded")

    monkeypatch.setattr(cv2, "imdecode", never)
    good = camera_jpegs()
    # the wrong size, by one pixel
    problem(
        post(client, {**good, "cam1": jpeg(161, 120)}),
        422,
        "161x120",
        "160x120",
        loc=["images", "cam1"],
    )
    # not an image, and empty
    problem(post(client, {**good, "cam2": b"GIF89a..."}), 422, "not a JPEG", loc=["images", "cam2"])
    problem(post(client, {**good, "cam2": b""}), 422, "empty", loc=["images", "cam2"])
    # decompression bombs: a few bytes claiming 60000x60000, JPEG and PNG
    problem(
        post(client, {**good, "cam3": jpeg_header_only(60000, 60000)}),
        422,
        "60000x60000",
        loc=["images", "cam3"],
    )
    png_bomb = b"\x89PNG\r\n\x1a\n" + _png_chunk(
        b"IHDR", struct.pack(">IIBBBBB", 60000, 60000, 8, 2, 0, 0, 0)
    )
    problem(post(client, {**good, "cam3": png_bomb}), 422, "60000x60000", loc=["images", "cam3"])
    # a JPEG kind libjpeg does not decode, a truncated one
    problem(
        post(client, {**good, "cam1": jpeg_header_only(160, 120, sof=0xC3)}),
        422,
        "unsupported JPEG",
        loc=["images", "cam1"],
    )
    problem(post(client, {**good, "cam1": good["cam1"][:40]}), 422, loc=["images", "cam1"])
    # one per camera: missing, unknown, twice
    problem(post(client, {"cam1": good["cam1"]}), 422, "no image for camera", loc=["images"])
    problem(post(client, {**good, "cam9": good["cam1"]}), 422, "cam9", loc=["images", "cam9"])
    twice = [("image", (f"{n}.jpg", b, "image/jpeg")) for n, b in good.items()]
    twice.append(("image", ("cam1.png", PNGS["cam1"], "image/png")))
    problem(post(client, files=twice), 422, "more than one image", loc=["images", "cam1"])
    # not a file part
    r = client.post(
        "/v1/jobs",
        data={"rig": json.dumps(RIG), "image": "cam1"},
        files=[("image", ("cam2.jpg", good["cam2"], "image/jpeg"))],
    )
    problem(r, 422, "file part", loc=["image"])


def test_images_with_silhouettes_or_odd_params_are_422(client, extra_present):
    good = camera_jpegs()
    files = [("image", (f"{n}.jpg", b, "image/jpeg")) for n, b in good.items()]
    files += [("silhouette", (f"{n}.png", b, "image/png")) for n, b in PNGS.items()]
    problem(post(client, files=files), 422, "not both", loc=["images"])
    problem(
        post(client, good, params={"segmentation": {"threshold": 2}}),
        422,
        loc=["params", "segmentation", "threshold"],
    )
    problem(post(client, good, params={"segmentation": False}), 422, loc=["params", "segmentation"])
    problem(post(client, good, params={"kind": "skeleton"}), 422, "not images", loc=["images"])
    # segmentation asked for, silhouettes sent
    sil = [("silhouette", (f"{n}.png", b, "image/png")) for n, b in PNGS.items()]
    problem(
        post(client, files=sil, params={"segmentation": True}),
        422,
        "needs images",
        loc=["params", "segmentation"],
    )


def test_json_body_images_are_checked_as_multipart_ones(client, extra_present):
    good = camera_jpegs()
    body = {
        "rig": RIG,
        "images": {n: base64.b64encode(b).decode() for n, b in good.items()},
        "params": {"resolution": 32},
    }
    body["images"]["cam2"] = base64.b64encode(jpeg(100, 100)).decode()
    r = client.post("/v1/jobs", json=body)
    problem(r, 422, "100x100", loc=["images", "cam2"])
    body["images"]["cam2"] = "not base64!"
    problem(client.post("/v1/jobs", json=body), 422, "base64", loc=["images", "cam2"])
    body["images"] = ["cam1"]
    problem(client.post("/v1/jobs", json=body), 422, loc=["images"])


def test_without_the_video_extra_images_are_422_naming_it(client, monkeypatch):
    # as if ai-edge-litert were not installed: its import fails, find_spec finds nothing
    monkeypatch.setitem(sys.modules, "ai_edge_litert", None)
    body = problem(post(client, camera_jpegs()), 422, "hullskel[video]", loc=["images"])
    assert "fetch-models" in body["detail"]
    # silhouettes are untouched by it
    files = [("silhouette", (f"{n}.png", b, "image/png")) for n, b in PNGS.items()]
    assert post(client, files=files).status_code == 202


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    import zlib

    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


# --------------------------------------------------------------------------- real images


@needs_models
def test_an_image_with_nobody_in_it_fails_saying_so(client):
    r = post(client, camera_jpegs(), params={"resolution": 32, "segmentation": True})
    assert r.status_code == 202, r.text
    job = done(client, r.json()["id"])
    assert job["status"] == "failed", job
    assert "nobody found" in json.dumps(job["error"]), job["error"]


def _demo_frame_jpegs(rig: dict, t: int = 0) -> dict[str, bytes]:
    """Frame t of each demo video as a JPEG at the rig camera's size (cam01/cam02 decode
    1080 wide, calibrated 1088: zero-padded on the right, as the shared masks are)."""
    from video_models import read_frames

    out = {}
    for c in rig["cameras"]:
        f = read_frames(c["name"], t + 1)[t]
        h, w = f.shape[:2]
        f = cv2.copyMakeBorder(f, 0, c["height"] - h, 0, c["width"] - w, cv2.BORDER_CONSTANT)
        ok, buf = cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 95])
        assert ok
        out[c["name"]] = buf.tobytes()
    return out


@needs_demo
@needs_models
def test_one_pose2sim_frame_as_images_through_the_api(client):
    """The worker's segmentation (a fresh PoseSegmenter per view) is the same as segmenting the
    same JPEGs here and sending the masks and the landmarks (as ``params.keypoints``): the
    same joints; with ``segmentation.keypoints`` false, the masks alone.  Against the job on the shared
    masks (made by mediapipe over the whole video, tracking) only a gross-failure bound: a
    single frame's joints move by tens of mm with masks at IoU 0.95-0.99 (frame 0: median
    49 mm from the raw frames, 101 mm from these JPEGs, measured when this test was written)."""
    from hullskel.worker.takes.segmentation import PoseSegmenter
    from hullskel.worker.takes.video import frame_keypoints, mask_png

    rig = json.loads((DEMO / "silhouettes_mediapipe" / "rig.json").read_text())
    images = _demo_frame_jpegs(rig)
    r = post(client, images, rig=rig, params={"segmentation": {"threshold": 0.5}})
    assert r.status_code == 202, r.text
    job = done(client, r.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    got = job["result"]
    assert "segment" in got["timings_ms"] and "decode" not in got["timings_ms"]
    assert sorted(got["joints"]) == sorted(got["joint_names"]) and len(got["joints"]) == 15

    def joints_of(pngs: dict[str, bytes], params: dict | None = None) -> dict:
        files = [("silhouette", (f"{n}.png", b, "image/png")) for n, b in pngs.items()]
        r = post(client, rig=rig, files=files, params=params or {})
        assert r.status_code == 202, r.text
        ref = done(client, r.json()["id"])
        assert ref["status"] == "succeeded", ref["error"]
        return ref["result"]["joints"]

    segs = {
        n: PoseSegmenter()(cv2.imdecode(np.frombuffer(b, np.uint8), 1), bgr=True)
        for n, b in images.items()
    }
    here = {n: mask_png(seg.mask) for n, seg in segs.items()}
    same = joints_of(here, {"keypoints": frame_keypoints(segs)})
    for k, v in same.items():
        assert np.allclose(got["joints"][k], v, atol=1e-6), (k, got["joints"][k], v)
    r = post(client, images, rig=rig, params={"segmentation": {"keypoints": False}})
    alone = done(client, r.json()["id"])["result"]["joints"]
    masks_alone = joints_of(here)
    for k, v in masks_alone.items():
        assert np.allclose(alone[k], v, atol=1e-6), (k, alone[k], v)
    assert any(not np.allclose(same[k], masks_alone[k], atol=1e-3) for k in same)
    masks = DEMO / "silhouettes_mediapipe" / "f000"
    shared = joints_of(
        {c["name"]: (masks / f"{c['name']}.png").read_bytes() for c in rig["cameras"]}
    )
    d = [np.linalg.norm(np.subtract(got["joints"][k], shared[k])) for k in shared]
    assert np.median(d) <= 200.0, sorted(np.round(d, 1))


def test_the_sdk_sends_images_as_image_parts(client, extra_present, tmp_path):
    from hullskel.service.client import Client

    (tmp_path / "x.jpg").write_bytes(jpeg(10, 10))
    images = {**camera_jpegs(), "cam3": tmp_path / "x.jpg", "cam2": PNGS["cam2"]}
    with Client("http://testserver") as sdk:
        req = sdk._core.submit_request(rig=RIG, images=images, params={"resolution": 32})
    names = [f[1][0] for f in req["files"] if f[0] == "image"]
    assert names == ["cam1.jpg", "cam2.png", "cam3.jpg"]
    r = client.request(req.pop("method"), req.pop("url"), **req)
    # cam2's PNG is a silhouette, a usable grey image; cam3 is the wrong size
    body = problem(r, 422, "10x10", loc=["images", "cam3"])
    assert [e["loc"] for e in body["errors"]] == [["images", "cam3"]]
