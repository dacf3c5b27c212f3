"""One frame, stage by stage: decode -> carve -> field -> skeleton -> rigid.

``run_frame`` is the whole method on in-memory silhouettes; ``run_job`` is the picklable
entry point that process pools and Dask workers call with PNG bytes.  Every stage is
timed (``timings_ms``) and reported through ``progress(stage, fraction)``.
"""

from __future__ import annotations

import io
import json
import math
import os
import struct
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from worker.camera import Rig, RigError, parse_rig
from worker.joint_set import BONES, JOINT_NAMES
from worker.png import decode_mask

SEGMENT_LENGTH_NAMES = (
    "torso_neck", "neck_head", "torso_hip", "hip_knee", "knee_ankle",
    "neck_shoulder", "shoulder_elbow", "elbow_wrist",
)  # fmt: skip
STAGES = ("carving", "field", "skeleton", "rigid", "done")
RESOLUTION_RANGE = (16, 384)  # above 384 the field alone needs several GB and seconds
FORCE_ORDER_RANGE = (1, 8)
MAX_PNG_BYTES = 32 * 1024 * 1024

Progress = Callable[[str, float], None]


class PipelineError(Exception):
    """A frame that could not be processed: ``step`` says where, ``detail`` why."""

    def __init__(self, step: str, detail: str, loc: list | None = None):
        self.step = step
        self.detail = detail
        self.loc = loc or []
        super().__init__(f"{step}: {detail}")

    def to_problem(self) -> dict[str, Any]:
        return {"step": self.step, "detail": self.detail, "loc": self.loc}


class InputError(PipelineError):
    """The input itself is invalid (the service answers 422 before queueing)."""

    def __init__(self, loc: list, msg: str):
        super().__init__("input", msg, loc)


# --------------------------------------------------------------------------- params


@dataclass
class Params:
    """Validated job parameters (API.md ``params``); lengths in rig units."""

    kind: str = "full"
    resolution: int = 128
    force_order: int = 3
    height: float | None = None
    segment_lengths: dict[str, float] | None = None
    facing_hint: np.ndarray | None = None
    fill_holes: int | None = None  # px; None: worker.carve.HOLE_FRACTION of the image, 0: off
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind, "resolution": self.resolution,
                               "force_order": self.force_order}
        subject: dict[str, Any] = {}
        if self.height is not None:
            subject["height"] = self.height
        if self.segment_lengths:
            subject["segment_lengths"] = dict(self.segment_lengths)
        if subject:
            out["subject"] = subject
        if self.facing_hint is not None:
            out["facing_hint"] = self.facing_hint.tolist()
        if self.fill_holes is not None:
            out["fill_holes"] = self.fill_holes
        return out


def _finite_positive(value: Any, loc: list) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(loc, "must be a number")
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise InputError(loc, f"must be a finite positive number, got {value!r}")
    return v


def _bounded_int(value: Any, lo: int, hi: int, loc: list) -> int:
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not math.isfinite(value) or value != int(value)):
        raise InputError(loc, f"must be an integer in {lo}..{hi}")
    v = int(value)
    if not lo <= v <= hi:
        raise InputError(loc, f"must be in {lo}..{hi}, got {v}")
    return v


def parse_params(params: dict[str, Any] | None) -> Params:
    """Validate API.md params; raise :class:`InputError` naming the field."""
    params = params or {}
    if not isinstance(params, dict):
        raise InputError(["params"], "must be a JSON object")
    p = Params()
    p.kind = params.get("kind", "full")
    if p.kind not in ("full", "carve", "skeleton"):
        raise InputError(["params", "kind"], "must be one of full, carve, skeleton")
    if "resolution" in params:
        p.resolution = _bounded_int(params["resolution"], *RESOLUTION_RANGE, ["params", "resolution"])
    if "force_order" in params:
        p.force_order = _bounded_int(params["force_order"], *FORCE_ORDER_RANGE, ["params", "force_order"])
    subject = params.get("subject") or {}
    if not isinstance(subject, dict):
        raise InputError(["params", "subject"], "must be a JSON object")
    if subject.get("height") is not None:
        p.height = _finite_positive(subject["height"], ["params", "subject", "height"])
    lengths = subject.get("segment_lengths")
    if lengths is not None:
        if not isinstance(lengths, dict):
            raise InputError(["params", "subject", "segment_lengths"], "must be a JSON object")
        unknown = sorted(set(lengths) - set(SEGMENT_LENGTH_NAMES))
        if unknown:
            raise InputError(["params", "subject", "segment_lengths", unknown[0]],
                             f"unknown segment; expected {', '.join(SEGMENT_LENGTH_NAMES)}")
        # 0 (as in API.md's example) means "not given": estimate that one from the subject.
        p.segment_lengths = {
            k: _finite_positive(v, ["params", "subject", "segment_lengths", k])
            for k, v in lengths.items() if v not in (0, None)
        } or None
    if params.get("fill_holes") is not None:
        p.fill_holes = _bounded_int(params["fill_holes"], 0, 10**8, ["params", "fill_holes"])
    hint = params.get("facing_hint")
    if hint is not None:
        try:
            h = np.asarray(hint, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(["params", "facing_hint"], "must be 3 numbers") from None
        if h.shape != (3,) or not np.all(np.isfinite(h)) or np.linalg.norm(h) < 1e-9:
            raise InputError(["params", "facing_hint"], "must be 3 finite numbers, not all zero")
        p.facing_hint = h / np.linalg.norm(h)
    p.extra = {k: v for k, v in params.items()
               if k not in ("kind", "resolution", "force_order", "subject", "facing_hint", "fill_holes")}
    return p


# --------------------------------------------------------------------------- decoding

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_header(data: bytes) -> tuple[int, int, int, int]:
    """(width, height, bit_depth, colour_type) from a PNG's IHDR, without decoding it."""
    if len(data) < 33 or data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR":
        raise ValueError("not a PNG image")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", data[16:26])
    if zlib.crc32(data[12:29]) != struct.unpack(">I", data[29:33])[0]:
        raise ValueError("PNG header is corrupt (bad IHDR checksum)")
    return width, height, bit_depth, colour_type


def decode_silhouette(data: bytes, width: int, height: int, loc: list) -> np.ndarray:
    """Bool (height, width) foreground mask from PNG bytes; nonzero = foreground.

    The header is checked against the camera before any pixel is decoded, so a
    decompression bomb costs nothing.  Grey (1-16 bit) and colour PNGs are accepted;
    colour counts as foreground where any colour channel is nonzero (alpha is ignored).
    """
    import cv2

    if len(data) > MAX_PNG_BYTES:
        raise InputError(loc, f"PNG larger than {MAX_PNG_BYTES} bytes")
    try:
        w, h, _, _ = png_header(data)
    except ValueError as exc:
        raise InputError(loc, str(exc)) from None
    if (w, h) != (width, height):
        raise InputError(loc, f"image is {w}x{h}, camera expects {width}x{height}")
    mask = decode_mask(data, width, height)  # 8/1-bit grey: the fast path (worker/png.py)
    if mask is not None:
        return mask
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.shape[:2] != (height, width):
        raise InputError(loc, "PNG could not be decoded (truncated or corrupt)")
    if img.ndim == 3:
        img = img[:, :, :3].max(axis=2)
    return img != 0


def decode_silhouettes(rig: Rig, pngs: dict[str, bytes]) -> dict[str, np.ndarray]:
    """Decode one PNG per camera of ``rig``; every camera needs exactly one."""
    unknown = sorted(set(pngs) - set(rig.names))
    if unknown:
        raise InputError(["silhouettes", unknown[0]],
                         f"no camera named {unknown[0]!r} in the rig (cameras: {', '.join(rig.names)})")
    missing = [n for n in rig.names if n not in pngs]
    if missing:
        raise InputError(["silhouettes", missing[0]], f"no silhouette for camera {missing[0]!r}")
    cams = rig.cameras
    pixels = sum(c.width * c.height for c in cams)
    pool = _decode_pool() if len(cams) > 1 and pixels >= PARALLEL_DECODE_PX else None
    if pool is None:
        return {c.name: decode_silhouette(pngs[c.name], c.width, c.height, ["silhouettes", c.name])
                for c in cams}
    # the decoders release the GIL: the cameras decode side by side (first error wins, in
    # camera order, exactly as the sequential loop would raise it)
    futures = [pool.submit(decode_silhouette, pngs[c.name], c.width, c.height,
                           ["silhouettes", c.name]) for c in cams]
    return {c.name: f.result() for c, f in zip(cams, futures, strict=True)}


# Below this many pixels a frame decodes on the job's own thread.  In the service the other
# core is busy at that moment (answering the submit, taking the long-poll), and the hand-offs
# cost more than they save: 7 VGA masks took 1.6 ms on one thread against 3.0 ms on two
# (bench/service.py, 1 worker on 2 cores).  Big frames still gain from parallel threads.
PARALLEL_DECODE_PX = 8_000_000

_DECODE_POOL: Any = None
_DECODE_POOL_PID = 0
_DECODE_LOCK = threading.Lock()  # guards the decode pool and the rig cache


def _decode_threads() -> int:
    """The worker's thread cap (worker/pool.py sets NUMBA_NUM_THREADS per worker), at most 8."""
    try:
        cap = int(os.environ.get("NUMBA_NUM_THREADS") or os.cpu_count() or 1)
    except ValueError:
        cap = os.cpu_count() or 1
    return max(1, min(8, cap))


def _decode_pool() -> Any:
    """One small thread pool per process (re-made after a fork), None when capped at 1 thread."""
    global _DECODE_POOL, _DECODE_POOL_PID
    if _DECODE_POOL is not None and _DECODE_POOL_PID == os.getpid():
        return _DECODE_POOL
    threads = _decode_threads()
    if threads < 2:
        return None
    with _DECODE_LOCK:
        if _DECODE_POOL is None or _DECODE_POOL_PID != os.getpid():
            from concurrent.futures import ThreadPoolExecutor

            _DECODE_POOL = ThreadPoolExecutor(threads, thread_name_prefix="hullskel-decode")
            _DECODE_POOL_PID = os.getpid()
    return _DECODE_POOL


def _canonical(data: Any) -> bytes:
    """Key-sorted JSON of ``data``: orjson (fast), or json where orjson wrote a ``null``
    (orjson writes NaN as null; json keeps NaN and null apart, so they never share a key)."""
    import orjson

    try:
        text = orjson.dumps(data, option=orjson.OPT_SORT_KEYS)
    except TypeError:
        text = b"null"
    if b"null" not in text:
        return text
    return json.dumps(data, sort_keys=True, allow_nan=True).encode()


_RIG_CACHE: dict[bytes, Rig] = {}
_RIG_CACHE_SIZE = 16


def parse_rig_cached(data: Any) -> Rig:
    """:func:`parse_rig`, remembered by the rig's JSON text (a rig sends the same one per frame).

    ``Rig`` is frozen, so sharing one between jobs is safe; only valid rigs are remembered.
    """
    try:
        key = _canonical(data)
    except (TypeError, ValueError):
        return parse_rig(data)
    rig = _RIG_CACHE.get(key)
    if rig is None:
        rig = parse_rig(data)
        with _DECODE_LOCK:  # the service validates on several threads at once
            while len(_RIG_CACHE) >= _RIG_CACHE_SIZE:
                _RIG_CACHE.pop(next(iter(_RIG_CACHE)))
            _RIG_CACHE[key] = rig
    return rig


# --------------------------------------------------------------------------- volumes


def volume_to_npz(occupancy: np.ndarray, origin: np.ndarray, voxel_size: float) -> bytes:
    """The .npz of ``hullskel run --volume``: occupancy [nz, ny, nx] bool, origin xyz, voxel_size."""
    buf = io.BytesIO()
    np.savez_compressed(buf, occupancy=occupancy.astype(bool), origin=np.asarray(origin, float),
                        voxel_size=np.float64(voxel_size))
    return buf.getvalue()


def volume_from_npz(data: bytes) -> tuple[np.ndarray, np.ndarray, float]:
    """Inverse of :func:`volume_to_npz`, validated (never unpickles)."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            occ = np.asarray(z["occupancy"]).astype(bool)
            origin = np.asarray(z["origin"], dtype=np.float64).reshape(-1)
            voxel = float(np.asarray(z["voxel_size"]).reshape(-1)[0])
    except Exception as exc:  # noqa: BLE001 - any malformed archive is the user's input
        raise InputError(["volume"], f"not a hullskel volume .npz ({type(exc).__name__})") from None
    if occ.ndim != 3 or origin.shape != (3,) or not np.all(np.isfinite(origin)):
        raise InputError(["volume"], "occupancy must be 3-D and origin 3 finite numbers")
    if not math.isfinite(voxel) or voxel <= 0:
        raise InputError(["volume", "voxel_size"], "must be a finite positive number")
    if max(occ.shape) > RESOLUTION_RANGE[1] + 8:
        raise InputError(["volume"], f"at most {RESOLUTION_RANGE[1]} voxels along a side")
    return occ, origin, voxel


# --------------------------------------------------------------------------- stages


def _noop(stage: str, fraction: float) -> None:
    pass


class _Clock:
    def __init__(self) -> None:
        self.t = time.perf_counter()
        self.timings: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name] = round(self.timings.get(name, 0.0) + (now - self.t) * 1e3, 3)
        self.t = now


def _volume_summary(hull) -> dict[str, Any]:
    return {
        "origin": [float(v) for v in hull.origin],
        "voxel_size": float(hull.voxel_size),
        "shape": list(hull.occupancy.shape),
        "occupied_voxels": int(hull.occupancy.sum()),
        "removed_voxels": int(hull.removed_voxels),
    }


def carve_stage(rig: Rig, silhouettes: dict[str, np.ndarray], p: Params):
    from worker.carve import CarveError, carve_hull, fill_silhouette_holes

    if p.fill_holes != 0:
        silhouettes = {n: fill_silhouette_holes(s, p.fill_holes) for n, s in silhouettes.items()}
    try:
        return carve_hull(rig, silhouettes, resolution=p.resolution)
    except CarveError as exc:
        raise PipelineError("carving", str(exc)) from None


def skeleton_stages(hull, rig_up: np.ndarray, p: Params, progress: Progress, clock: _Clock,
                    warnings: list[str]) -> dict[str, Any]:
    """Field, curve skeleton and (for ``full`` jobs) the rigid skeleton of one hull."""
    from worker.critical import critical_points
    from worker.field import repulsive_field
    from worker.streamlines import trace_skeleton

    progress("field", 0.35)
    fld = repulsive_field(hull.occupancy, force_order=p.force_order)
    clock.lap("field")
    progress("skeleton", 0.6)
    crit = critical_points(fld.vectors, fld.inside)
    skel = trace_skeleton(fld, crit, hull.origin, hull.voxel_size)
    clock.lap("skeleton")
    # polylines as API.md has them, plus the graph behind them (nodes and edges, world)
    out: dict[str, Any] = {"curve_skeleton": skel.to_result(), "curve_skeleton_graph": skel.to_graph()}
    if p.kind == "skeleton":
        return out
    from worker.rigid import RigidError, rigid_skeleton

    progress("rigid", 0.85)
    try:
        rigid = rigid_skeleton(skel.polylines, hull, rig_up, p)
    except RigidError as exc:
        raise PipelineError(f"rigid.{exc.step}", exc.detail) from None
    clock.lap("rigid")
    warnings.extend(rigid.warnings)
    out.update(
        joint_names=list(JOINT_NAMES),
        joints={n: [float(v) for v in rigid.joints[n]] for n in JOINT_NAMES},
        bones=[list(b) for b in BONES],
        segments={k: np.asarray(v, float).tolist() for k, v in rigid.segments.items()},
        confidence=rigid.confidence,
    )
    return out


def run_frame(rig: Rig, silhouettes: dict[str, np.ndarray], params: dict | Params | None = None,
              progress: Progress | None = None) -> dict[str, Any]:
    """The Result (API.md) of one frame from in-memory boolean silhouettes."""
    p = params if isinstance(params, Params) else parse_params(params)
    progress = progress or _noop
    clock = _Clock()
    from worker.carve import OUT_OF_VIEW_POLICY

    warnings: list[str] = [OUT_OF_VIEW_POLICY]
    progress("carving", 0.05)
    hull = carve_stage(rig, silhouettes, p)
    clock.lap("carve")
    if hull.removed_voxels:
        warnings.append(f"clean-up removed {hull.removed_voxels} voxels (phantoms, noise)")
    result: dict[str, Any] = {"volume": _volume_summary(hull)}
    if p.kind != "carve":
        result.update(skeleton_stages(hull, rig.up, p, progress, clock, warnings))
    return _finish(result, clock, warnings, progress, hull)


def _finish(result: dict, clock: _Clock, warnings: list[str], progress: Progress, hull) -> dict:
    clock.timings["total"] = round(sum(clock.timings.values()), 3)
    result["timings_ms"] = clock.timings
    result["warnings"] = warnings
    result["_hull"] = hull  # removed by run_job; lets in-process callers keep the volume
    progress("done", 1.0)
    return result


def run_job(payload: dict[str, Any], progress: Progress | None = None) -> dict[str, Any]:
    """Picklable entry for pools: rig dict + PNG bytes (or a volume) -> Result dict.

    A ``carve`` job's result carries ``volume_npz`` (bytes) for the service to store, and
    with ``payload["want_preview"]`` any job's carries ``preview_png`` (bytes).
    """
    progress = progress or _noop
    clock = _Clock()
    try:
        rig = parse_rig_cached(payload.get("rig"))
    except RigError as exc:
        raise InputError(["rig", *exc.errors[0]["loc"]], exc.errors[0]["msg"]) from None
    p = parse_params(payload.get("params"))
    if p.kind == "skeleton":
        if payload.get("volume") is None:
            raise InputError(["volume"], "a skeleton job needs a volume (.npz) or a carve job id")
        occ, origin, voxel = volume_from_npz(payload["volume"])
        from worker.carve import Hull

        hull = Hull(occ, origin, voxel, removed_voxels=0)  # uploaded: nothing was cleaned
        clock.lap("decode")
        warnings: list[str] = []
        result: dict[str, Any] = {"volume": _volume_summary(hull)}
        result.update(skeleton_stages(hull, rig.up, p, progress, clock, warnings))
        result = _finish(result, clock, warnings, progress, hull)
    else:
        sils = decode_silhouettes(rig, payload.get("silhouettes") or {})
        clock.lap("decode")
        result = run_frame(rig, sils, p, progress)
        result["timings_ms"]["decode"] = clock.timings["decode"]
        result["timings_ms"]["total"] = round(result["timings_ms"]["total"] + clock.timings["decode"], 3)
    if payload.get("want_preview"):  # PNG bytes for GET /v1/jobs/{id}/preview.png, run --preview
        from worker.preview import preview_png

        try:
            result["preview_png"] = preview_png(rig, None if p.kind == "skeleton" else sils, result)
        except Exception as exc:  # noqa: BLE001 - a picture never fails the job
            result["warnings"].append(f"no preview: {type(exc).__name__}: {exc}")
    hull = result.pop("_hull")
    if p.kind == "carve" or payload.get("want_volume"):
        result["volume_npz"] = volume_to_npz(hull.occupancy, hull.origin, hull.voxel_size)
    return result


def warm_up() -> None:
    """Compile every Numba kernel once (a worker calls this before it reports ready)."""
    from worker import png
    from worker.synthetic import sample_capture

    png.warm_up()
    rig, sils, _ = sample_capture()
    run_frame(rig, sils, {"resolution": 32})
