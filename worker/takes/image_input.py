"""Jobs that carry camera images (JPEG/PNG frames) instead of silhouettes.

``POST /v1/jobs`` with ``image`` parts and ``params.segmentation``: the service checks each
image's header (:func:`image_size`: format and size read from the first bytes, nothing
decoded) against its camera and that the video extra is there (:func:`video_extra_problem`,
which imports nothing); the worker (``pipeline.run_job``) then segments each view with a
fresh :class:`~hullskel.worker.takes.segmentation.PoseSegmenter` (one frame, no track:
the detector runs on it) in :func:`segment_images`, and carves the masks as it would
uploaded silhouettes.

``params.segmentation``: ``true`` (the defaults) or an object with ``threshold`` (mask
probability in (0, 1), 0.5) and ``raw`` (true: no clean-up, the threshold alone).
"""

from __future__ import annotations

import importlib.util
import struct
from collections.abc import Mapping
from typing import Any

import numpy as np
from hullskel.worker.io.models import EXTRA_HINT, VideoExtraMissing, find_models
from hullskel.worker.params import InputError, PipelineError

SEGMENTATION_KEYS = ("threshold", "raw", "keypoints")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# SOF markers libjpeg (OpenCV) decodes: baseline, extended sequential, progressive (Huffman)
_SOF_DECODED = {0xC0: "baseline", 0xC1: "extended", 0xC2: "progressive"}
_SOF_OTHER = {0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


class ImageError(ValueError):
    """An image whose header cannot be read or is not one we decode (the message says why)."""


def parse_segmentation(value: Any, loc: list | None = None) -> dict | None:
    """``params.segmentation`` checked: None when absent or false, else the options (``{}``
    for ``true``).  Raises :class:`InputError` naming the field."""
    loc = loc or ["params", "segmentation"]
    if value is None or value is False:
        return None
    if value is True:
        return {}
    if not isinstance(value, dict):
        raise InputError(loc, "must be true, false or an object (threshold, raw, keypoints)")
    unknown = sorted(set(value) - set(SEGMENTATION_KEYS))
    if unknown:
        raise InputError(
            [*loc, str(unknown[0])[:64]], f"unknown option; expected {', '.join(SEGMENTATION_KEYS)}"
        )
    out: dict[str, Any] = {}
    if value.get("threshold") is not None:
        t = value["threshold"]
        if (
            isinstance(t, bool)
            or not isinstance(t, (int, float))
            or not 0.0 < float(t) < 1.0  # also refuses NaN
        ):
            raise InputError([*loc, "threshold"], "must be a number between 0 and 1 (exclusive)")
        out["threshold"] = float(t)
    if value.get("raw") is not None:
        if not isinstance(value["raw"], bool):
            raise InputError([*loc, "raw"], "must be true or false")
        out["raw"] = value["raw"]
    if value.get("keypoints") is not None:
        if not isinstance(value["keypoints"], bool):
            raise InputError([*loc, "keypoints"], "must be true or false")
        out["keypoints"] = value["keypoints"]
    return out


def video_extra_problem() -> str | None:
    """Why image jobs cannot run here (the LiteRT runtime or the models missing), or None.

    Imports nothing: the runtime is looked up with ``importlib.util.find_spec`` and the model
    files found by name (their hashes are checked where they are loaded, in the worker)."""
    try:
        spec = importlib.util.find_spec("ai_edge_litert")
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return (
            "image parts need person segmentation, and the LiteRT runtime (package "
            f"ai-edge-litert) is not installed: {EXTRA_HINT}; or send silhouettes"
        )
    try:
        find_models(verify=False)
    except VideoExtraMissing as exc:
        return f"image parts need person segmentation: {exc}"
    return None


def _jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a JPEG's frame header (SOFn), walking the marker segments."""
    n, at = len(data), 2
    while True:
        if at >= n or data[at] != 0xFF:
            raise ImageError(f"JPEG: no marker at byte {at} (truncated or not a JPEG)")
        while at < n and data[at] == 0xFF:  # fill bytes
            at += 1
        if at >= n:
            raise ImageError("JPEG: truncated before its frame header")
        m = data[at]
        at += 1
        if m == 0x01 or 0xD0 <= m <= 0xD7:  # standalone markers
            continue
        if m in (0xD9, 0xDA, 0xD8):
            raise ImageError("JPEG: no frame header (SOF) before the image data")
        if at + 2 > n:
            raise ImageError("JPEG: truncated segment")
        (length,) = struct.unpack(">H", data[at : at + 2])
        if length < 2 or at + length > n:
            raise ImageError(f"JPEG: segment 0xFF{m:02X} of length {length} runs past the file")
        if m in _SOF_DECODED or m in _SOF_OTHER:
            if m in _SOF_OTHER:
                raise ImageError(
                    f"unsupported JPEG (frame type 0xFF{m:02X}: lossless, hierarchical or "
                    "arithmetic-coded); send baseline or progressive JPEGs, or PNGs"
                )
            if length < 8:
                raise ImageError("JPEG: frame header too short")
            precision, h, w, comps = struct.unpack(">BHHB", data[at + 2 : at + 8])
            if precision != 8 or comps not in (1, 3):
                raise ImageError(
                    f"unsupported JPEG ({precision}-bit, {comps} components); send 8-bit grey "
                    "or colour JPEGs"
                )
            if h == 0:
                raise ImageError("JPEG: height 0 (defined later by a DNL marker): unsupported")
            return w, h
        at += length


def image_size(data: bytes) -> tuple[str, int, int]:
    """("png" | "jpeg", width, height) from the image's header; nothing is decoded.
    Raises :class:`ImageError` for anything else (the message says why)."""
    if not data:
        raise ImageError("empty file (0 bytes), not an image")
    if data.startswith(_PNG_SIGNATURE):
        from hullskel.worker.io.png import PngStructureError, read_header

        try:
            h = read_header(data)
        except PngStructureError as exc:
            raise ImageError(str(exc)) from None
        return "png", h.width, h.height
    if data.startswith(b"\xff\xd8"):
        w, h = _jpeg_size(data)
        return "jpeg", w, h
    raise ImageError("not a JPEG or PNG image (by its first bytes)")


_verified: set[str] = set()  # model folders whose hashes this process has checked


def segment_images(
    rig,
    images: Mapping[str, bytes],
    segmentation: Any = True,
    keypoints_out: dict | None = None,
) -> dict[str, np.ndarray]:
    """{camera: bool mask} of the person in each camera's image: each decoded (after its
    header's size is checked against the camera) and segmented by a fresh PoseSegmenter.

    With ``keypoints_out`` (and the option ``keypoints`` not false) it receives each
    camera's BlazePose landmarks mapped to our joints (``params.keypoints``' format, as a
    video take's frames carry them: ``video.frame_keypoints``), for the body fit."""
    import cv2
    from hullskel.worker.takes.segmentation import PoseSegmenter

    opts = parse_segmentation(True if segmentation is None else segmentation) or {}
    kw: dict[str, Any] = {"threshold": opts.get("threshold", 0.5)}
    if opts.get("raw"):
        kw.update(keep_largest=False, fill_holes=False)
    try:
        models = str(find_models(verify=False))
    except VideoExtraMissing as exc:
        raise PipelineError("segmentation", str(exc)) from None
    out: dict[str, np.ndarray] = {}
    for cam in rig.cameras:
        loc = ["images", cam.name]
        data = images.get(cam.name)
        if data is None:
            raise InputError(loc, f"no image for camera {cam.name!r}")
        try:
            _fmt, w, h = image_size(data)
        except ImageError as exc:
            raise InputError(loc, str(exc)) from None
        if (w, h) != (cam.width, cam.height):
            raise InputError(loc, f"image is {w}x{h}, camera expects {cam.width}x{cam.height}")
        frame = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if frame is None or frame.shape[:2] != (h, w):
            raise InputError(loc, "the image could not be decoded (corrupt or truncated)")
        try:
            seg = PoseSegmenter(models, verify_models=models not in _verified, **kw)
        except VideoExtraMissing as exc:
            raise PipelineError("segmentation", str(exc)) from None
        _verified.add(models)
        found = seg(frame, bgr=True)
        out[cam.name] = mask = found.mask
        if not mask.any():
            raise PipelineError("segmentation", f"nobody found in camera {cam.name}'s image")
        if keypoints_out is not None and opts.get("keypoints", True):
            from hullskel.worker.rigid.fit.keypoints import from_blazepose

            joints = from_blazepose(found.landmarks)
            if joints:
                keypoints_out[cam.name] = joints
    return out
