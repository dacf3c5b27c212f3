"""Hostile input (issue 7): each case is a clear 4xx at submit or a failed job that says why,
and the service keeps serving.  Runs the real pipeline in-process (thread executor)."""

from __future__ import annotations

import base64
import json
import struct
import zlib

import cv2
import numpy as np
import pytest
from app_clients import PROBLEM, done, problem, thread_app_client
from service_fakes import box_rig, box_silhouettes

RIG = box_rig()
PNGS = box_silhouettes(RIG)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with thread_app_client(
        tmp_path_factory.mktemp("hostile"),
        "hullskel.worker.pipeline:run_job",
        max_body_bytes=4 * 1024 * 1024,
        max_queue=16,
    ) as c:
        yield c
        assert c.get("/readyz").status_code == 200  # still serving after all of it


def files_of(pngs):
    return [("silhouette", (f"{n}.png", b, "image/png")) for n, b in pngs.items()]


def post(client, pngs=None, rig=RIG, params=None, files=None, data=None):
    data = (
        data
        if data is not None
        else {
            "rig": json.dumps(rig, allow_nan=True),
            "params": json.dumps(params or {"resolution": 32}),
        }
    )
    return client.post(
        "/v1/jobs", data=data, files=files if files is not None else files_of(pngs or PNGS)
    )


def png(img) -> bytes:
    return cv2.imencode(".png", img)[1].tobytes()


def chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_header_only(w, h, depth=8, colour=0, body=b"") -> bytes:
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))
        + body
    )


def each_camera(fn):
    return {c["name"]: fn(c) for c in RIG["cameras"]}


# --------------------------------------------------------------------------- images


def test_decompression_bombs_are_refused_from_the_header(client, monkeypatch):
    import hullskel.worker.io.png as fast_png

    def never(*args, **kwargs):
        raise AssertionError("a refused upload was inflated or decoded")

    # refused from the header: nothing on the submit path inflates or decodes pixels
    monkeypatch.setattr(fast_png, "inflate_exact", never)  # what decode_mask inflates with
    monkeypatch.setattr(cv2, "imdecode", never)
    bomb = png_header_only(
        60000, 60000, body=chunk(b"IDAT", zlib.compress(b"\0" * 2**20)) + chunk(b"IEND", b"")
    )
    problem(post(client, {**PNGS, "cam1": bomb}), 422, "60000x60000", loc=["silhouettes", "cam1"])
    # a camera that really is that big: the decoded size and the job's pixel budget refuse it
    big = json.loads(json.dumps(RIG))
    big["cameras"][0].update(width=16384, height=16384)
    problem(
        post(client, {**PNGS, "cam1": png_header_only(16384, 16384, 16, 6)}, rig=big),
        422,
        "MiB",
        loc=["silhouettes", "cam1"],
    )
    for cam in big["cameras"]:
        cam.update(width=16384, height=16384)
    problem(post(client, rig=big), 422, "Mpx", loc=["rig", "cameras"])


def test_truncated_and_corrupt_pngs_are_422_at_submit(client):
    good = PNGS["cam2"]
    problem(
        post(client, {**PNGS, "cam2": good[: len(good) // 2]}),
        422,
        "truncated",
        loc=["silhouettes", "cam2"],
    )
    problem(post(client, {**PNGS, "cam2": good[:-12]}), 422, "truncated")  # no IEND
    flipped = bytearray(good)
    flipped[60] ^= 0xFF
    problem(post(client, {**PNGS, "cam2": bytes(flipped)}), 422, "checksum")
    no_data = png_header_only(
        RIG["cameras"][1]["width"], RIG["cameras"][1]["height"], body=chunk(b"IEND", b"")
    )
    problem(post(client, {**PNGS, "cam2": no_data}), 422, "IDAT")


def test_16_bit_colour_palette_and_alpha_pngs_are_accepted(client):
    """As documented: nonzero in any colour channel is foreground; alpha is ignored."""
    grey = {
        n: cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_GRAYSCALE) for n, b in PNGS.items()
    }
    variants = {
        "grey16": {n: png(g.astype(np.uint16) * 257) for n, g in grey.items()},
        "rgb": {
            n: png(np.dstack([np.zeros_like(g), g, np.zeros_like(g)])) for n, g in grey.items()
        },
        "rgba": {n: png(np.dstack([g, g, g, np.full_like(g, 255)])) for n, g in grey.items()},
        "1bit-ish": {n: png((g > 0).astype(np.uint8)) for n, g in grey.items()},
    }
    reference = done(client, post(client).json()["id"])
    assert reference["status"] == "succeeded", reference["error"]
    for name, pngs in variants.items():
        job = done(client, post(client, pngs).json()["id"])
        assert job["status"] == "succeeded", (name, job)
        assert (
            job["result"]["volume"]["occupied_voxels"]
            == reference["result"]["volume"]["occupied_voxels"]
        )
    bad_depth = png_header_only(160, 120, depth=16, colour=3, body=chunk(b"IEND", b""))
    problem(post(client, {**PNGS, "cam1": bad_depth}), 422, "unsupported PNG")


def test_non_images_and_zero_size_images(client):
    for junk in (b"GIF89a\x01\x00\x01\x00", b"", b"\x89PNG\r\n\x1a\n", b"<svg/>", b"\0" * 4096):
        problem(post(client, {**PNGS, "cam3": junk}), 422, loc=["silhouettes", "cam3"])
    problem(
        post(client, {**PNGS, "cam3": png_header_only(0, 0, body=chunk(b"IEND", b""))}), 422, "0x0"
    )


def test_all_foreground_and_all_background_fail_with_a_reason(client):
    empty = each_camera(lambda c: png(np.zeros((c["height"], c["width"]), np.uint8)))
    job = done(client, post(client, empty).json()["id"])
    assert job["status"] == "failed" and job["error"]["status"] == 422, job
    assert job["error"]["step"] == "carving" and "empty silhouette" in job["error"]["detail"]
    full = each_camera(lambda c: png(np.full((c["height"], c["width"]), 255, np.uint8)))
    job = done(client, post(client, full).json()["id"])
    if job["status"] == "failed":  # a blob that fills every view has no human skeleton
        assert job["error"]["detail"] and job["error"]["step"], job
    else:
        assert job["status"] == "succeeded" and job["result"]["warnings"], job


# --------------------------------------------------------------------------- parts and cameras


def test_duplicated_missing_and_odd_parts(client):
    dup = files_of(PNGS) + [("silhouette", ("cam1.png", PNGS["cam1"], "image/png"))]
    problem(post(client, files=dup), 422, "more than one", loc=["silhouettes", "cam1"])
    problem(
        post(client, {k: v for k, v in PNGS.items() if k != "cam2"}),
        422,
        loc=["silhouettes", "cam2"],
    )
    r = client.post(
        "/v1/jobs",
        files=files_of(PNGS) + [("rig", (None, json.dumps(RIG))), ("rig", (None, json.dumps(RIG)))],
    )
    problem(r, 422, "more than once", loc=["rig"])
    problem(post(client, files=[*files_of(PNGS), ("silhouette", ("", b"x", "image/png"))]), 422)
    problem(
        post(client, files=[*files_of(PNGS), ("volume", (None, "ünïcode ☃"))]), 422, loc=["volume"]
    )
    problem(post(client, {**PNGS, "camX": PNGS["cam1"]}), 422, loc=["silhouettes", "camX"])


def test_ten_thousand_cameras(client):
    many = {
        "units": "mm",
        "cameras": [dict(RIG["cameras"][0], name=f"c{i}") for i in range(10_000)],
    }
    r = client.post("/v1/rigs", json=many)  # 300,000 JSON values: refused before parsing the rig
    problem(r, 400, "more than 200000 values")
    many["cameras"] = many["cameras"][:65]
    problem(client.post("/v1/rigs", json=many), 422, "at most 64 cameras")
    problem(
        client.post(
            "/v1/jobs", json={"rig": RIG, "silhouettes": {f"c{i}": "AAAA" for i in range(10_000)}}
        ),
        422,
        "at most 64 silhouettes",
    )
    parts = [("silhouette", (f"c{i}.png", b"x", "image/png")) for i in range(10_000)]
    r = post(client, files=parts)
    assert r.status_code in (400, 413, 422) and r.headers["content-type"].startswith(PROBLEM)


# --------------------------------------------------------------------------- JSON


def raw_json(client, path, text):
    return client.post(path, content=text, headers={"content-type": "application/json"})


def test_huge_deep_and_ambiguous_json(client):
    problem(raw_json(client, "/v1/rigs", '{"a": "' + "x" * (5 * 2**20) + '"}'), 413)  # > 4 MiB
    problem(raw_json(client, "/v1/jobs", "[" * 200_000 + "]" * 200_000), 400, "nested")
    problem(raw_json(client, "/v1/rigs", "[" * 100_000), 400)
    problem(raw_json(client, "/v1/rigs", "[" * 5000 + "]" * 5000), 400, "nested")
    problem(
        raw_json(client, "/v1/jobs", '{"params": ' + '{"a": ' * 40 + "1" + "}" * 41),
        400,
        "nested deeper than 32",
    )
    problem(
        raw_json(client, "/v1/rigs", '{"units": "mm", "units": "m", "cameras": []}'),
        400,
        "duplicate key",
    )
    problem(raw_json(client, "/v1/rigs", '{"units": ' + "9" * 5000 + "}"), 400)
    problem(raw_json(client, "/v1/rigs", '{"units": "\\ud800"}'), 400, "Unicode")
    problem(
        raw_json(
            client,
            "/v1/jobs",
            '{"rig": '
            + json.dumps(RIG)
            + ', "silhouettes": {'
            + ", ".join(f'"{n}": "{base64.b64encode(b).decode()}"' for n, b in PNGS.items())
            + ', "cam1": "AAAA"}}',
        ),
        400,
        "duplicate key",
    )
    problem(raw_json(client, "/v1/jobs", "[" + ",".join(["0"] * 300_000) + "]"), 400, "values")


def test_nan_and_infinity_anywhere(client):
    for where in (("cameras", 0, "t", 1), ("cameras", 0, "K", 0, 0), ("up", 2)):
        bad = json.loads(json.dumps(RIG))
        target = bad
        for k in where[:-1]:
            target = target[k]
        target[where[-1]] = float("nan")
        problem(
            client.post(
                "/v1/rigs",
                content=json.dumps(bad, allow_nan=True),
                headers={"content-type": "application/json"},
            ),
            422,
        )
    extra = dict(
        RIG,
        note=float("inf"),
        cameras=[dict(RIG["cameras"][0], extra=[float("nan")]), *RIG["cameras"][1:]],
    )
    body = problem(
        client.post(
            "/v1/rigs",
            content=json.dumps(extra, allow_nan=True),
            headers={"content-type": "application/json"},
        ),
        422,
        "finite",
    )
    assert {tuple(e["loc"]) for e in body["errors"]} == {("note",), ("cameras", 0, "extra", 0)}
    problem(
        post(client, params={"resolution": 32, "facing_hint": [float("nan"), 0, 1]}),
        422,
        loc=["params", "facing_hint"],
    )
    problem(
        post(client, params={"resolution": 32, "anything": float("-inf")}),
        422,
        loc=["params", "anything"],
    )
    problem(post(client, rig=extra), 422, loc=["rig", "note"])


@pytest.mark.parametrize("value", [10**9, 0, -1, 15, 385, 1e308, 32.5, "128", True, None, [64]])
def test_absurd_resolution_is_bounded(client, value):
    body = problem(post(client, params={"resolution": value}), 422, loc=["params", "resolution"])
    assert "16..384" in body["detail"]


def test_odd_query_values(client):
    job = done(client, post(client).json()["id"])
    assert client.get(f"/v1/jobs/{job['id']}", params={"wait": "inf"}).status_code == 200
    assert client.get(f"/v1/jobs/{job['id']}", params={"wait": "nan"}).status_code == 422
    token = base64.urlsafe_b64encode(b"9" * 30).decode()
    problem(client.get("/v1/jobs", params={"page_token": token}), 400)
    problem(client.get("/v1/jobs", params={"page_token": "x" * 100}), 422)
    assert client.get("/v1/jobs/" + "j" * 5000).status_code == 404
