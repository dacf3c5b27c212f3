"""``hullskel segment``: person silhouettes from ordinary video, as frame folders for a take.

Needs the ``video`` extra (LiteRT and the models of ``hullskel fetch-models``); the work is
``hullskel.worker.takes.video`` / ``.segmentation``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from hullskel.service.cli.common import KEYPOINTS_FILE, die


def _load_rig(path: str) -> dict:
    """Rig JSON, or any calibration ``hullskel rig convert`` reads (Pose2Sim TOML, ...)."""
    from hullskel.worker.hull.camera import RigError
    from hullskel.worker.io.calibration import load_calibration

    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SystemExit(die(f"cannot read rig {path}: {exc}")) from None
    try:
        return load_calibration(data, name_hint=p.name)
    except RigError as exc:
        for e in exc.errors:
            print(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}", file=sys.stderr)
        raise SystemExit(die(f"cannot read rig {path}")) from None


def cmd_segment(args: argparse.Namespace) -> int:
    """Videos (or image folders) per camera -> OUT/fNNN/<camera>.png, one folder per frame."""
    from hullskel.service.progress import ProgressBar
    from hullskel.worker.io.calibration import dump_calibration
    from hullskel.worker.io.models import VideoExtraMissing
    from hullskel.worker.takes import video as V
    from hullskel.worker.takes.segmentation import PoseSegmenter

    rig = _load_rig(args.rig)
    names = [c["name"] for c in rig["cameras"]]
    sizes = {c["name"]: (int(c["width"]), int(c["height"])) for c in rig["cameras"]}
    if args.threshold is not None and not 0.0 < args.threshold < 1.0:
        return die("--threshold must be between 0 and 1")
    if args.frames is not None and args.frames < 1:
        return die("--frames must be at least 1")
    if args.threads < 1:
        return die("--threads must be at least 1")
    kw: dict[str, Any] = {"num_threads": args.threads}
    if args.threshold is not None:
        kw["threshold"] = args.threshold
    if args.raw:
        kw.update(keep_largest=False, fill_holes=False)
    try:
        PoseSegmenter(args.models, **kw)  # the extra's error before any file is opened
    except VideoExtraMissing as exc:
        return die(str(exc))
    sources: dict[str, Any] = {}
    try:
        offsets = V.parse_offsets(args.offset or [], names)
        sources = V.match_cameras(args.inputs, names)
        extra = sorted(set(offsets) - set(sources))
        if extra:
            return die(f"--offset for camera(s) without an input: {', '.join(extra)}")
        total = V.take_length(sources, offsets)
        if args.frames is not None:
            total = args.frames if total is None else min(total, args.frames)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "rig.json").write_text(dump_calibration(rig, "json") + "\n")
        if not args.quiet:
            unused = [n for n in names if n not in sources]
            print(
                f"{len(sources)} camera(s): "
                + ", ".join(f"{c} <- {_describe(s)}" for c, s in sources.items())
                + (f"; no input for {', '.join(unused)}" if unused else ""),
                file=sys.stderr,
            )
        import cv2

        written = 0
        t0 = time.perf_counter()
        with ProgressBar(total or 0, "segment", enabled=not args.quiet) as bar:
            for fr in V.segment_sources(
                sources,
                sizes,
                offsets=offsets,
                max_frames=args.frames,
                make_segmenter=lambda: PoseSegmenter(args.models, verify_models=False, **kw),
            ):
                d = out / V.frame_folder_name(fr.index, total)
                d.mkdir(exist_ok=True)
                for cam, m in fr.masks.items():
                    (d / f"{cam}.png").write_bytes(V.mask_png(m, args.bits))
                    if args.overlay:
                        od = out / "overlay" / cam
                        od.mkdir(parents=True, exist_ok=True)
                        pic = V.overlay_picture(fr.frames[cam], fr.segmentations[cam])
                        cv2.imwrite(str(od / f"{d.name}.jpg"), pic, [cv2.IMWRITE_JPEG_QUALITY, 85])
                kps = V.frame_keypoints(fr.segmentations)  # for the fit (params.keypoints)
                if kps:
                    (d / KEYPOINTS_FILE).write_text(json.dumps(kps))
                lost = [c for c, s in fr.segmentations.items() if s.landmarks is None]
                written += 1
                if total is None or written > total:
                    bar.total = written
                bar.advance(note=f"nobody in {', '.join(lost)}" if lost else "")
    except V.VideoError as exc:
        return die(str(exc))
    finally:
        for s in sources.values():
            s.close()
    if written == 0:
        return die("no frame could be read from every input", 1)
    if not args.quiet:
        dt = time.perf_counter() - t0
        print(
            f"wrote {written} frame folder(s) of {len(sources)} mask(s) and rig.json in {out} "
            f"({1000 * dt / (written * len(sources)):.0f} ms per view)"
            + (f", overlays in {out / 'overlay'}" if args.overlay else ""),
            file=sys.stderr,
        )
    return 0


def _describe(src: Any) -> str:
    paths = getattr(src, "paths", None)
    if paths is not None:
        return f"{len(paths)} images in {paths[0].parent}" if paths else "no images"
    return str(src.path.name)


def add_parser(sub: Any) -> None:
    s = sub.add_parser(
        "segment",
        help="person silhouettes from videos (the video extra): OUT/fNNN/<camera>.png",
        description=(
            "Segment the person in each camera's video (or folder of frame images), matched to "
            "the rig's cameras by file name, frames by index; write one folder per frame of "
            "<camera>.png masks (and OUT/rig.json) for `hullskel run` / `hullskel take`."
        ),
    )
    s.add_argument(
        "inputs",
        nargs="+",
        metavar="VIDEO_OR_FOLDER",
        help="one video or image folder per camera, named after it (cam01.mp4), or frame "
        "folders of <camera>.<image>",
    )
    s.add_argument("--rig", required=True, help="rig JSON or a calibration (Pose2Sim TOML, ...)")
    s.add_argument("--out", required=True, help="output folder (fNNN/<camera>.png)")
    s.add_argument(
        "--offset",
        action="append",
        metavar="CAM=N",
        help="skip the first N frames of camera CAM (unsynchronised starts); repeatable",
    )
    s.add_argument("--frames", type=int, help="at most this many frames")
    s.add_argument("--overlay", action="store_true", help="also OUT/overlay/<camera>/fNNN.jpg")
    s.add_argument("--bits", type=int, choices=(1, 8), default=8, help="mask PNG depth (8)")
    s.add_argument("--threshold", type=float, help="mask probability threshold (0.5)")
    s.add_argument("--raw", action="store_true", help="no clean-up, threshold only")
    s.add_argument("--models", help="models folder (default: see `hullskel fetch-models`)")
    s.add_argument("--threads", type=int, default=1, help="LiteRT threads per model (1)")
    s.add_argument("-q", "--quiet", action="store_true")
    s.set_defaults(fn=cmd_segment)
