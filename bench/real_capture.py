"""Agreement with a real capture: the Pose2Sim demo (4 cameras, a real person, 100 frames).

    .venv/bin/python bench/real_capture.py                  # every frame, single frames
    .venv/bin/python bench/real_capture.py --frames 0:100:10 --resolution 128

Each frame's person masks (``../shared/data/pose2sim_demo_singleperson/silhouettes_mediapipe``,
made by a segmentation model) go through the whole pipeline in this process, as ``hullskel
run`` would; the joints are compared with the capture's triangulated MediaPipe keypoints. That
reference is an estimate, not truth (its SOURCE.txt): BlazePose's hips and shoulders are not
anatomical joint centres, so agreement below ~40 mm means nothing; the bench is for gross
errors (arms lost in the torso, left/right swapped). Also printed "as a take": the frames sent
one by one to a take through the service's own code (``hullskel.service.takes``: held
segment lengths, the previous frame's pose as the fit's extra start, left/right across frames,
flagged frames bridged, the filter; see ``as_take``), each frame run again as a job.

    .venv/bin/python bench/real_capture.py --mode take --no-fit-start   # the take, no extra start

    .venv/bin/python bench/real_capture.py --keypoints      # silhouettes alone vs + keypoints

``--keypoints``: the videos segmented by our own segmentation (``hullskel segment``'s code:
``hullskel.worker.takes.video``, one BlazePose tracker per camera, frames in order; cached
under :data:`CACHE`, outside the repository), and every frame run twice, interleaved, on
those masks: as they are, and with the segmentation's 2-D landmarks as ``params.keypoints``
(the body fit's keypoint term), single frames and as a take (``--shared-masks``: the
shared MediaPipe masks instead of ours, with our keypoints). The reference is triangulated
from MediaPipe's own 2-D landmarks, BlazePose's as ours: agreement with keypoints in the
energy is partly circular (the keypoints pull the joints towards where that reference's
views put them), so the gain is an upper bound of what keypoints bring against an
independent reference.

Prints per-joint medians, the per-frame median and p90, the share of frames within 50 and
100 mm, how often left and right agree with the reference, and the pipeline's median ms.
Every frame is distinct (no input repeats); the rig cache is the only cache touched (and,
with ``--keypoints``, the segmentation's, which is made once).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from hullskel.service.cli.common import KEYPOINTS_FILE  # the folders hullskel segment writes

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "pose2sim_demo_singleperson" / "silhouettes_mediapipe"
VIDEOS = DATA.parent / "videos"
#: Our own segmentation of the videos (masks and landmarks), made once: the footage is
#: internal-only, so it stays out of the repository.
CACHE = Path("/tmp/hullskel-bench-cache/pose2sim_segmentation")
LIMB_JOINTS = tuple(
    f"{s}_{j}"
    for s in ("left", "right")
    for j in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
)


def other_side(name: str) -> str:
    return "right" + name[4:] if name.startswith("left") else "left" + name[5:]


def frame_agreement(pred: dict, ref: dict) -> tuple[float, bool, dict[str, float]]:
    """Mean distance over the reference's joints, whether left/right agree, per-joint distances.

    Left/right agree when the prediction is closer to the reference as labelled than with
    every left and right label swapped (the same rule as ``../shared/tools/score_real.py``).
    """
    names = [j for j in LIMB_JOINTS if j in ref and j in pred]
    d = {j: float(np.linalg.norm(np.asarray(pred[j]) - np.asarray(ref[j]))) for j in names}
    swapped = [
        float(np.linalg.norm(np.asarray(pred[other_side(j)]) - np.asarray(ref[j]))) for j in names
    ]
    return float(np.mean(list(d.values()))), bool(np.mean(list(d.values())) <= np.mean(swapped)), d


def summarise(label: str, per_frame: dict[str, dict], ref: dict) -> dict:
    errs, lr, per_joint, named = [], [], {j: [] for j in LIMB_JOINTS}, []
    for f, joints in per_frame.items():
        if joints is None:
            continue
        e, ok, d = frame_agreement(joints, ref[f])
        errs.append(e)
        named.append(f)
        lr.append(ok)
        for j, v in d.items():
            per_joint[j].append(v)
    errs_a = np.array(errs)
    out = {
        "label": label,
        "frames": len(per_frame),
        "with_joints": len(errs),
        "median_mm": float(np.median(errs_a)) if len(errs_a) else float("nan"),
        "p90_mm": float(np.percentile(errs_a, 90)) if len(errs_a) else float("nan"),
        "max_mm": float(errs_a.max()) if len(errs_a) else float("nan"),
        "worst_frame": named[int(np.argmax(errs_a))] if len(errs_a) else None,
        "over_150": [f for f, e in zip(named, errs, strict=True) if e > 150],
        "within_50": float(np.mean(errs_a <= 50)) if len(errs_a) else 0.0,
        "within_100": float(np.mean(errs_a <= 100)) if len(errs_a) else 0.0,
        "left_right": float(np.mean(lr)) if lr else 0.0,
        "per_joint_median_mm": {j: float(np.median(v)) for j, v in per_joint.items() if v},
    }
    print(
        f"{label:<14} frames {out['with_joints']}/{out['frames']}  median {out['median_mm']:.0f} mm  "
        f"p90 {out['p90_mm']:.0f}  max {out['max_mm']:.0f} ({out['worst_frame']}, "
        f"{len(out['over_150'])} over 150)  <=50 mm {out['within_50']:.0%}  "
        f"<=100 mm {out['within_100']:.0%}  left/right {out['left_right']:.0%}"
    )
    pj = out["per_joint_median_mm"]
    print(
        "  per joint (median mm): " + "  ".join(f"{j} {pj[j]:.0f}" for j in LIMB_JOINTS if j in pj)
    )
    return out


def our_segmentation(
    rig_json: dict, n_frames: int, cache: Path = CACHE
) -> dict[str, tuple[dict[str, bytes], dict]]:
    """{frame name: (PNG masks per camera, ``params.keypoints``)} of the first ``n_frames``
    frames by our own segmentation of the videos (as ``hullskel segment`` makes them: one
    tracker per camera over the frames in order, masks fitted to the rig's sizes, the
    landmarks mapped by ``keypoints.from_blazepose``); read from ``cache`` (:data:`CACHE`)
    when it holds as many frames."""
    from hullskel.worker.takes import video as V
    from hullskel.worker.takes.segmentation import PoseSegmenter

    names = [c["name"] for c in rig_json["cameras"]]
    done = cache / "done.json"
    if not (done.is_file() and json.loads(done.read_text())["frames"] >= n_frames):
        sizes = {c["name"]: (int(c["width"]), int(c["height"])) for c in rig_json["cameras"]}
        sources = V.match_cameras([VIDEOS / f"{n}.mp4" for n in names], names)
        t0 = time.perf_counter()
        n = 0
        try:
            for fr in V.segment_sources(sources, sizes, max_frames=n_frames,
                                        make_segmenter=lambda: PoseSegmenter(num_threads=1)):  # fmt: skip
                d = cache / f"f{fr.index:03d}"
                d.mkdir(parents=True, exist_ok=True)
                for cam, m in fr.masks.items():
                    (d / f"{cam}.png").write_bytes(V.mask_png(m, 8))
                (d / KEYPOINTS_FILE).write_text(json.dumps(V.frame_keypoints(fr.segmentations)))
                n += 1
        finally:
            for src in sources.values():
                src.close()
        done.write_text(json.dumps({"frames": n}))
        print(f"segmented {n} frames x {len(names)} views in {time.perf_counter() - t0:.0f} s "
              f"(cached in {cache})")  # fmt: skip
    out = {}
    for k in range(n_frames):
        d = cache / f"f{k:03d}"
        pngs = {n: (d / f"{n}.png").read_bytes() for n in names}
        out[d.name] = (pngs, json.loads((d / KEYPOINTS_FILE).read_text()))
    return out


def as_take(
    rig_json: dict,
    frames: list[tuple[str, dict[str, bytes]]],
    params: dict,
    fps: float,
    hold: int,
    fit_start: bool,
    frame_params: list[dict | None] | None = None,
) -> tuple[dict[str, dict | None], dict]:
    """The frames as the service's take gives them, sent one after the other.

    The service's own path, in this process and on a temporary store: the take is validated
    and made as ``POST /v1/takes`` makes it; before each frame the held lengths are refreshed
    and the frame's params made as ``POST /v1/takes/{id}/frames`` would (held segment lengths,
    the previous frame's joints as the fit's extra start: ``frame_job_params``); each job runs
    as a worker runs it (``run_job`` on the PNG bytes) and its result is stored as the job
    manager stores it; the tracks are ``GET /v1/takes/{id}/tracks``'s (left/right, flagged
    frames, bridging, the filter).  Each frame is sent once the one before it has ended, so
    every frame but the first has its previous frame to start from (a client that sends
    faster gets fewer: ``previous_joints``).  Only HTTP and the queue are left out.
    ``frame_params``: each frame's own params (``POST /v1/takes/{id}/frames``' ``params``,
    e.g. its ``keypoints``), in order.

    Returns ``({frame name: joints or None}, stats)``.
    """
    import tempfile

    from hullskel.service import takes as T
    from hullskel.service.jobs import dumps
    from hullskel.service.store import Store
    from hullskel.worker.joint_set import JOINT_NAMES
    from hullskel.worker.pipeline import run_job

    with tempfile.TemporaryDirectory() as tmp:
        store = Store(Path(tmp))
        takes = T.TakeStore(store)
        # the default 6 Hz filter needs more than 12 fps (every 5th frame or more often)
        body = {"rig": rig_json, "params": params, "fps": fps, "hold_segment_lengths": hold}
        body["filter"] = fps > 2 * T.DEFAULT_FILTER["cutoff_hz"]
        cols = T.validate_take(body, store)
        take = takes.create(tenant=None, **cols)
        starts, ms = 0, []
        for slot, (_, pngs) in enumerate(frames):
            take = T.refresh_lengths(takes, take, T.frame_states(takes, store, take))
            given = frame_params[slot] if frame_params else None
            if fit_start:
                fparams, held = T.frame_job_params(takes, store, take, slot, given)
            else:
                fparams, held = T.frame_params(take, given)
            starts += "fit_start" in fparams
            job = store.create_job(
                kind="full",
                rig=take["rig"],
                params=fparams,
                pngs=pngs,
                volume=None,
                source_job=None,
                idempotency_key=None,
                request_hash=None,
            )
            takes.add_frame(take["id"], slot, slot, None, job["id"], held)
            store.update_job(job["id"], ("queued",), status="running")
            t0 = time.perf_counter()
            try:
                result = run_job({"rig": take["rig"], "params": fparams, "silhouettes": pngs})
                for blob in ("volume_npz", "preview_png"):
                    result.pop(blob, None)
                store.finish_job(job["id"], "succeeded", result=dumps(result))
            except Exception as exc:  # noqa: BLE001 - a failed frame is a failed job, as in the service
                print(f"take slot {slot}: {type(exc).__name__}: {exc}", file=sys.stderr)
                store.finish_job(job["id"], "failed", error={"detail": str(exc)})
            ms.append((time.perf_counter() - t0) * 1e3)
        states = T.frame_states(takes, store, take)
        take = T.refresh_lengths(takes, take, states)
        tracks, first = T.track_array(take, states)
        store.close()
    out: dict[str, dict | None] = {}
    for i, (name, _) in enumerate(frames):
        row = tracks.joints[i - first] if 0 <= i - first < len(tracks.joints) else None
        ok = row is not None and np.isfinite(row).all()
        out[name] = {j: row[k] for k, j in enumerate(JOINT_NAMES)} if ok else None
    stats = {
        "fit_start_frames": starts,
        "median_job_ms": float(np.median(ms)) if ms else float("nan"),
        "flagged": int(tracks.flagged.sum()),
        "bridged": int(tracks.bridged.sum()),
        "relabelled_legs": int(tracks.swaps[:, 0].sum()),
        "relabelled_arms": int(tracks.swaps[:, 1].sum()),
        "segment_lengths_from": take["segment_lengths_from"],
        "segment_lengths": take["segment_lengths"],
    }
    print(
        f"take: median {stats['median_job_ms']:.0f} ms a job; {starts} frames started from the "
        f"one before, {stats['flagged']} flagged "
        f"({stats['bridged']} bridged), relabelled legs {stats['relabelled_legs']} arms "
        f"{stats['relabelled_arms']}, lengths held from slots {stats['segment_lengths_from']}"
    )
    return out, stats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="0:100:1", help="start:stop:step of the 100 frames")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--params", help="extra params JSON (e.g. '{\"fit\": false}')")
    ap.add_argument("--mode", choices=("both", "single", "take"), default="both")
    ap.add_argument("--hold", type=int, default=3, help="the take's hold_segment_lengths")
    ap.add_argument(
        "--no-fit-start", action="store_true", help="the take's frames without the previous pose"
    )
    ap.add_argument(
        "--keypoints",
        action="store_true",
        help="our segmentation of the videos: silhouettes alone vs + its 2-D keypoints",
    )
    ap.add_argument(
        "--shared-masks", action="store_true", help="--keypoints on the shared MediaPipe masks"
    )
    ap.add_argument("--cache", default=str(CACHE), help="--keypoints: the segmentation's cache")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench" / "real_capture.json"))
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"skipped: {DATA} is not there (it sits in ../shared beside the repo)")
        return 0
    from hullskel.worker.hull.camera import parse_rig
    from hullskel.worker.io.silhouettes import decode_silhouettes
    from hullskel.worker.pipeline import run_frame

    rig_json = json.loads((DATA / "rig.json").read_text())
    rig = parse_rig(rig_json)
    ref = json.loads((DATA / "reference_mediapipe_triangulated.json").read_text())
    a, b, c = (int(x) for x in args.frames.split(":"))
    params = {"resolution": args.resolution, **(json.loads(args.params) if args.params else {})}
    frames = [
        (
            f"f{k:03d}",
            {
                cam.name: (DATA / f"f{k:03d}" / f"{cam.name}.png").read_bytes()
                for cam in rig.cameras
            },
        )
        for k in range(a, b, c)
    ]
    report: dict = {"frames": args.frames, "params": params}
    if args.keypoints:
        report.update(with_keypoints(args, rig_json, rig, ref, params, (a, b, c), frames))
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(report, indent=2))
        return 0
    if args.mode in ("both", "single"):
        per_frame, ms = {}, []
        for name, pngs in frames:
            t0 = time.perf_counter()
            sils = decode_silhouettes(rig, pngs)
            try:
                result = run_frame(rig, sils, params)
                per_frame[name] = {j: np.asarray(v, float) for j, v in result["joints"].items()}
            except Exception as exc:  # noqa: BLE001 - a failed frame is counted, not fatal
                print(f"{name}: {type(exc).__name__}: {exc}", file=sys.stderr)
                per_frame[name] = None
            ms.append((time.perf_counter() - t0) * 1e3)
        print(
            f"pipeline: median {np.median(ms):.0f} ms a frame (decode included), "
            f"resolution {args.resolution}"
        )
        report["single"] = summarise("single frames", per_frame, ref)
        report["median_ms"] = float(np.median(ms))
    if args.mode in ("both", "take"):
        # the capture is 60 fps; every c-th frame is 60 / c
        joints, stats = as_take(
            rig_json, frames, params, 60.0 / c, args.hold, not args.no_fit_start
        )
        report["take"] = {**summarise("as a take", joints, ref), **stats}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2))
    return 0


def with_keypoints(args, rig_json, rig, ref, params, abc, shared_frames) -> dict:
    """``--keypoints``: each frame alone and with its keypoints (interleaved, the order
    alternating), single frames and as a take; the report's ``keypoints`` part."""
    from hullskel.worker.io.silhouettes import decode_silhouettes
    from hullskel.worker.pipeline import run_frame

    a, b, c = abc
    seg = our_segmentation(rig_json, b, Path(args.cache))
    names = [f"f{k:03d}" for k in range(a, b, c)]
    if args.shared_masks:
        frames = shared_frames
    else:
        frames = [(n, seg[n][0]) for n in names]
    kps = [seg[n][1] for n in names]
    n_kp = [sum(len(v) for v in k.values()) for k in kps]
    masks = "shared MediaPipe masks" if args.shared_masks else "our segmentation's masks"
    print(f"{len(frames)} frames, {masks}; keypoints per frame: median {np.median(n_kp):.0f} "
          f"of {13 * len(rig.cameras)}")  # fmt: skip
    out: dict = {"masks": masks}
    hows = ("silhouettes", "silhouettes+keypoints")
    if args.mode in ("both", "single"):
        per = {h: {} for h in hows}
        ms: dict[str, list[float]] = {h: [] for h in hows}
        fit_ms: dict[str, list[float]] = {h: [] for h in hows}
        for i, ((name, pngs), kp) in enumerate(zip(frames, kps, strict=True)):
            for h in hows if i % 2 == 0 else hows[::-1]:
                p = {**params, "keypoints": kp} if h == hows[1] else params
                t0 = time.perf_counter()
                try:
                    res = run_frame(rig, decode_silhouettes(rig, pngs), p)
                    per[h][name] = {j: np.asarray(v, float) for j, v in res["joints"].items()}
                    fit_ms[h].append(float(res["timings_ms"].get("fit", np.nan)))
                except Exception as exc:  # noqa: BLE001 - a failed frame is counted, not fatal
                    print(f"{name} ({h}): {type(exc).__name__}: {exc}", file=sys.stderr)
                    per[h][name] = None
                ms[h].append((time.perf_counter() - t0) * 1e3)
        for h in hows:
            print(f"{h}: pipeline median {np.median(ms[h]):.0f} ms a frame, fit "
                  f"{np.nanmedian(fit_ms[h]):.1f} ms")  # fmt: skip
            out[f"single {h}"] = {
                **summarise(f"single, {h[12:] or 'alone'}", per[h], ref),
                "median_ms": float(np.median(ms[h])),
                "fit_median_ms": float(np.nanmedian(fit_ms[h])),
            }
    if args.mode in ("both", "take"):
        fit_start = not args.no_fit_start
        for h in hows:
            fp = [{"keypoints": k} for k in kps] if h == hows[1] else None
            joints, stats = as_take(rig_json, frames, params, 60.0 / c, args.hold, fit_start, fp)
            out[f"take {h}"] = {**summarise(f"take, {h[12:] or 'alone'}", joints, ref), **stats}
    return {"keypoints": out}


if __name__ == "__main__":
    sys.exit(main())
