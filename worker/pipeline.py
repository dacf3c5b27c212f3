"""One frame, stage by stage: decode -> carve -> field -> skeleton -> rigid -> fit.

``run_frame`` is the whole method on in-memory silhouettes; ``run_job`` is the picklable
entry point that process pools and Dask workers call with PNG bytes.  Every stage is
timed (``timings_ms``) and reported through ``progress(stage, fraction)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from hullskel.worker.hull.camera import Rig, RigError
from hullskel.worker.io.rig_cache import parse_rig_cached
from hullskel.worker.io.silhouettes import decode_silhouettes
from hullskel.worker.io.volume import volume_from_npz, volume_to_npz
from hullskel.worker.joint_set import BONES, JOINT_NAMES
from hullskel.worker.params import (
    InputError,
    Params,
    PipelineError,
    keypoint_camera_errors,
    parse_params,
)
from hullskel.worker.stages import STAGE_WEIGHT

Progress = Callable[[str, float], None]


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
    from hullskel.worker.hull.carve import CarveError, carve_hull, fill_silhouette_holes

    if p.fill_holes != 0:
        silhouettes = {n: fill_silhouette_holes(s, p.fill_holes) for n, s in silhouettes.items()}
    try:
        return carve_hull(rig, silhouettes, resolution=p.resolution)
    except CarveError as exc:
        raise PipelineError("carving", str(exc)) from None


def skeleton_stages(
    hull,
    rig_up: np.ndarray,
    p: Params,
    progress: Progress,
    clock: _Clock,
    warnings: list[str],
    rig: Rig | None = None,
    silhouettes: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Field, curve skeleton and (for ``full`` jobs) the rigid skeleton of one hull, then
    (with ``params.fit`` and the silhouettes at hand) the body fit."""
    from hullskel.worker.curve.critical import critical_points
    from hullskel.worker.curve.field import repulsive_field
    from hullskel.worker.curve.streamlines import trace_skeleton

    progress("field", STAGE_WEIGHT["field"])
    fld = repulsive_field(hull.occupancy, force_order=p.force_order)
    clock.lap("field")
    progress("skeleton", STAGE_WEIGHT["skeleton"])
    crit = critical_points(fld.vectors, fld.inside)
    skel = trace_skeleton(fld, crit, hull.origin, hull.voxel_size)
    clock.lap("skeleton")
    # polylines as API.md has them, plus the graph behind them (nodes and edges, world)
    out: dict[str, Any] = {
        "curve_skeleton": skel.to_result(),
        "curve_skeleton_graph": skel.to_graph(),
    }
    if p.kind == "skeleton":
        return out
    from hullskel.worker.rigid.skeleton import RigidError, rigid_skeleton

    progress("rigid", STAGE_WEIGHT["rigid"])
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
    if p.fit and rig is not None and silhouettes:
        out.update(fit_stage(rig, silhouettes, rigid, p, progress, clock, warnings))
    return out


def fit_stage(
    rig: Rig,
    silhouettes: dict[str, np.ndarray],
    rigid,
    p: Params,
    progress: Progress,
    clock: _Clock,
    warnings: list[str],
) -> dict[str, Any]:
    """The body fit (``hullskel.worker.rigid.fit``) from the rigid joints: the fitted joints,
    confidences and the ``fit`` summary (with the segment lengths of the fitted joints, rig
    units: fitted from the silhouettes unless ``params.subject.segment_lengths`` gave
    them); a fit that fails keeps the rigid answer and warns."""
    from hullskel.worker.rigid.fit import fit_body
    from hullskel.worker.rigid.joints import segment_lengths

    progress("fit", STAGE_WEIGHT["fit"])
    try:
        f = fit_body(
            rig,
            silhouettes,
            rigid.joints,
            rigid.height,
            segments=rigid.segments,
            lengths=segment_lengths(rigid.height, p.segment_lengths),
            up=rig.up,
            rigid_confidence=rigid.confidence,
            scale_free=p.height is None and not p.segment_lengths,
            free_lengths=not p.segment_lengths,
            # the holes the carve filled: a drop-out inside the body would push the
            # model's outline out of it (filled on the fit's coarser levels, cheaper)
            fill_holes=p.fill_holes,
            extra_starts={"fit_start": p.fit_start} if p.fit_start else None,
            keypoints=p.keypoints,
        )
    except Exception as exc:  # noqa: BLE001 - the fit never fails a frame the rigid stage answered
        clock.lap("fit")
        warnings.append(f"fit skipped ({type(exc).__name__}: {exc}); the rigid joints stand")
        return {}
    clock.lap("fit")
    return {
        "joints": {n: [float(v) for v in f.joints[n]] for n in JOINT_NAMES},
        "confidence": f.confidence,
        "fit": {
            "hypothesis": f.hypothesis,
            "energy": f.energy,
            "iterations": f.iterations,
            "ms": f.ms,
            # five significant digits: rigs are in mm or in m
            "lengths": {k: float(f"{v:.5g}") for k, v in f.lengths.items()},
            # the 2-D keypoints that joined the energy (params.keypoints; 0 without)
            "keypoints": f.keypoints,
            # the limbs re-seeded after the winner's fit (hanging, raised, flipped)
            "reseeded": dict(f.reseeded),
        },
    }


def run_frame(
    rig: Rig,
    silhouettes: dict[str, np.ndarray],
    params: dict | Params | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The Result (API.md) of one frame from in-memory boolean silhouettes."""
    p = params if isinstance(params, Params) else parse_params(params)
    progress = progress or _noop
    clock = _Clock()
    from hullskel.worker.hull.carve import OUT_OF_VIEW_POLICY

    warnings: list[str] = [OUT_OF_VIEW_POLICY]
    progress("carving", STAGE_WEIGHT["carving"])
    hull = carve_stage(rig, silhouettes, p)
    clock.lap("carve")
    if hull.removed_voxels:
        warnings.append(f"clean-up removed {hull.removed_voxels} voxels (phantoms, noise)")
    result: dict[str, Any] = {"volume": _volume_summary(hull)}
    if p.kind != "carve":
        result.update(skeleton_stages(hull, rig.up, p, progress, clock, warnings, rig, silhouettes))
    return _finish(result, clock, warnings, progress, hull)


def _finish(result: dict, clock: _Clock, warnings: list[str], progress: Progress, hull) -> dict:
    clock.timings["total"] = round(sum(clock.timings.values()), 3)
    result["timings_ms"] = clock.timings
    result["warnings"] = warnings
    result["_hull"] = hull  # removed by run_job; lets in-process callers keep the volume
    progress("done", STAGE_WEIGHT["done"])
    return result


def run_job(payload: dict[str, Any], progress: Progress | None = None) -> dict[str, Any]:
    """Picklable entry for pools: rig dict + PNG bytes (or a volume, or camera images under
    ``payload["images"]``, segmented first) -> Result dict.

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
    for err in keypoint_camera_errors(p.keypoints, rig.names):  # as the service checks it
        raise InputError(err["loc"], err["msg"])
    if p.kind == "skeleton":
        if payload.get("volume") is None:
            raise InputError(["volume"], "a skeleton job needs a volume (.npz) or a carve job id")
        occ, origin, voxel = volume_from_npz(payload["volume"])
        from hullskel.worker.hull.carve import Hull

        hull = Hull(occ, origin, voxel, removed_voxels=0)  # uploaded: nothing was cleaned
        clock.lap("decode")
        warnings: list[str] = []
        result: dict[str, Any] = {"volume": _volume_summary(hull)}
        result.update(skeleton_stages(hull, rig.up, p, progress, clock, warnings))
        result = _finish(result, clock, warnings, progress, hull)
    else:
        images = payload.get("images")
        if images:  # camera images (params.segmentation): the person segmented per view
            from hullskel.worker.takes.image_input import segment_images

            found: dict = {}
            sils = segment_images(
                rig, images, (payload.get("params") or {}).get("segmentation"), found
            )
            if found and p.keypoints is None:  # the landmarks help the fit (keypoints.py)
                p.keypoints = found
        else:
            sils = decode_silhouettes(rig, payload.get("silhouettes") or {})
        step = "segment" if images else "decode"
        clock.lap(step)
        result = run_frame(rig, sils, p, progress)
        result["timings_ms"][step] = clock.timings[step]
        result["timings_ms"]["total"] = round(
            result["timings_ms"]["total"] + clock.timings[step], 3
        )
    if payload.get("want_preview"):  # PNG bytes for GET /v1/jobs/{id}/preview.png, run --preview
        from hullskel.worker.takes.preview import preview_png

        try:
            result["preview_png"] = preview_png(rig, None if p.kind == "skeleton" else sils, result)
        except Exception as exc:  # noqa: BLE001 - a picture never fails the job
            result["warnings"].append(f"no preview: {type(exc).__name__}: {exc}")
    hull = result.pop("_hull")
    if p.kind == "carve" or payload.get("want_volume"):
        result["volume_npz"] = volume_to_npz(hull.occupancy, hull.origin, hull.voxel_size)
    return result


def warm_up(spectra: bool = True) -> None:
    """Compile every Numba kernel once and, with ``spectra``, compute the kernel spectra
    of the FFT shapes frames at the default resolution mostly take
    (:func:`hullskel.worker.curve.field.warm_spectra`), so that a stream of distinct
    frames finds them cached.  A worker calls this before it reports ready."""
    from hullskel.worker.io import png
    from hullskel.worker.io.capture import SAMPLE_DIR, sample_capture

    png.warm_up()
    rig, _, _ = sample_capture()
    # The real paths with the real argument types, at the default params: a frame at a low
    # resolution never reached the FFT field's kernels, and a toy PNG compiled the unfilter
    # kernel for other types, so a cold worker compiled those on its first job.
    pngs = {cam.name: (SAMPLE_DIR / f"{cam.name}.png").read_bytes() for cam in rig.cameras}
    run_frame(rig, decode_silhouettes(rig, pngs), {})
    if spectra:
        from hullskel.worker.curve.field import warm_spectra

        warm_spectra(Params().resolution, Params().force_order)
