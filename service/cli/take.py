"""``hullskel take``: a sequence of frame folders through a running service.

With ``--videos`` the command segments each camera's video first (``hullskel segment``'s
code, the ``video`` extra) into a temporary folder of frame folders, then sends those as the
take: segment + take + export in one command.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from hullskel.service.cli.common import (
    EXPORT_FORMATS,
    KEYPOINTS_FILE,
    die,
    write_text,
)

# --------------------------------------------------------------------------- take


def cmd_take(args: argparse.Namespace) -> int:
    """Send a folder per frame (``<camera>.png`` each) as a take, with a progress bar; with
    ``--videos``, segment the videos into such folders first."""
    if args.videos:
        return _take_from_videos(args)
    if not args.frames:
        return die("give frame folders (<camera>.png each), or --videos")
    if args.offset or args.max_frames is not None or args.keep_masks:
        return die("--offset, --max-frames and --keep-masks go with --videos")
    return _take(args, [Path(p) for p in args.frames])


def _take_from_videos(args: argparse.Namespace) -> int:
    """``hullskel segment`` into a temporary folder (or --keep-masks DIR), then the take."""
    from hullskel.service.cli.segment import cmd_segment

    if args.frames:
        return die("give --videos or frame folders, not both")
    if not args.rig:
        return die("--videos needs --rig (rig JSON or calibration: the cameras' names and sizes)")
    with tempfile.TemporaryDirectory(prefix="hullskel-take-") as tmp:
        out = Path(args.keep_masks) if args.keep_masks else Path(tmp)
        seg = argparse.Namespace(
            inputs=args.videos,
            rig=args.rig,
            out=str(out),
            offset=args.offset,
            frames=args.max_frames,
            overlay=False,
            bits=1,
            threshold=args.threshold,
            raw=False,
            models=args.models,
            threads=1,
            quiet=args.quiet,
        )
        code = cmd_segment(seg)
        if code != 0:
            return code
        frames = sorted(p for p in out.iterdir() if p.is_dir() and p.name[:1] == "f")
        # the rig as segment wrote it (JSON, mm): its camera names are the masks' names
        args = argparse.Namespace(**{**vars(args), "rig": str(out / "rig.json"), "rig_id": None})
        return _take(args, frames)


def _take(args: argparse.Namespace, frames: list[Path]) -> int:
    from hullskel.service.progress import ProgressBar

    bad = [str(p) for p in frames if not p.is_dir()]
    if bad:
        return die(f"not a folder: {', '.join(bad)}")
    body: dict[str, Any] = {"fps": args.fps, "hold_segment_lengths": args.hold}
    if args.rig_id:
        body["rig_id"] = args.rig_id
    else:
        try:
            body["rig"] = json.loads(Path(args.rig).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError) as exc:
            return die(f"cannot read rig {args.rig}: {exc}")
    if args.params:
        body["params"] = json.loads(Path(args.params).read_text())
    if args.no_filter:
        body["filter"] = False
    elif args.cutoff is not None:
        body["filter"] = {"cutoff_hz": args.cutoff}
    from hullskel.service.client import APIError, Client

    try:
        with Client(args.url, api_key=args.api_key, timeout=args.http_timeout) as hs:
            take = hs.create_take(**body)
            print(f"take {take.id}", file=sys.stderr)
            with ProgressBar(len(frames), "sent", enabled=not args.quiet) as bar:
                for i, folder in enumerate(frames):
                    pngs = {p.stem: p.read_bytes() for p in sorted(folder.glob("*.png"))}
                    # the segmentation's 2-D keypoints, when `hullskel segment` wrote them
                    kp = folder / KEYPOINTS_FILE
                    fp = {"keypoints": json.loads(kp.read_text())} if kp.is_file() else None
                    # a full queue (429) is waited out as the server says, by the SDK
                    hs.add_frame(
                        take.id, silhouettes=pngs, index=i, params=fp,
                        idempotency_key=f"{take.id}-{i}",
                    )  # fmt: skip
                    bar.advance(note=folder.name)
            deadline = time.monotonic() + args.timeout
            with ProgressBar(len(frames), "done", enabled=not args.quiet) as bar:
                while True:
                    take = hs.get_take(take.id)
                    c = take.counts
                    ended = c["succeeded"] + c["failed"] + c["cancelled"]
                    bar.update(ended, note=f"{c['failed']} failed" if c["failed"] else "")
                    if take.done or time.monotonic() > deadline:
                        break
                    time.sleep(0.5)
            if not take.done:
                return die(f"take {take.id} not done after {args.timeout} s", 1)
            if args.export:
                fmt = Path(args.export).suffix.lstrip(".").lower()
                if fmt not in EXPORT_FORMATS:
                    return die(
                        f"--export needs a .bvh, .trc, .csv or .json name, got {args.export}"
                    )
                write_text(args.export, hs.export_take(take.id, fmt))
    except APIError as exc:
        for e in exc.errors:
            print(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}", file=sys.stderr)
        return die(str(exc), 1 if exc.status == 409 else 2)
    view = take.model_dump()
    print(json.dumps({k: view[k] for k in ("id", "counts", "segment_lengths", "links")}, indent=2))
    return 1 if take.counts["succeeded"] == 0 else 0


def add_parser(sub: Any) -> None:
    t = sub.add_parser(
        "take",
        help="send a sequence (a folder per frame, or videos) to a running service",
        description=(
            "Send frame folders of <camera>.png silhouettes as a take; or, with --videos, "
            "segment the person in each camera's video first (the video extra: `hullskel "
            "segment`), cameras matched to the rig by file name, frames by index."
        ),
    )
    t.add_argument("frames", nargs="*", help="frame folders of <camera>.png, in order")
    t.add_argument(
        "--videos",
        nargs="+",
        metavar="VIDEO_OR_FOLDER",
        help="one video (or image folder) per camera, named after it (cam01.mp4): segmented "
        "with the video extra, then sent as the take",
    )
    t.add_argument("--url", default="http://127.0.0.1:8000")
    g = t.add_mutually_exclusive_group(required=True)
    g.add_argument("--rig", help="rig JSON (with --videos: or a calibration, Pose2Sim TOML ...)")
    g.add_argument("--rig-id", help="a registered rig (not with --videos)")
    t.add_argument("--params", help="params JSON for every frame")
    t.add_argument("--fps", type=float, default=30.0)
    t.add_argument(
        "--hold",
        type=int,
        default=3,
        help="good frames after which segment lengths are held (0: never)",
    )
    t.add_argument("--cutoff", type=float, help="Butterworth cutoff, Hz (default 6)")
    t.add_argument("--no-filter", action="store_true")
    t.add_argument("--export", help="write the take's tracks here (.bvh, .trc, .csv, .json)")
    t.add_argument("--timeout", type=float, default=3600.0, help="seconds to wait for the frames")
    t.add_argument("--api-key")
    t.add_argument("--http-timeout", type=float, default=60.0)
    v = t.add_argument_group("with --videos")
    v.add_argument(
        "--offset",
        action="append",
        metavar="CAM=N",
        help="skip the first N frames of camera CAM (unsynchronised starts); repeatable",
    )
    v.add_argument("--max-frames", type=int, help="at most this many frames")
    v.add_argument("--threshold", type=float, help="mask probability threshold (0.5)")
    v.add_argument("--models", help="models folder (default: see `hullskel fetch-models`)")
    v.add_argument("--keep-masks", metavar="DIR", help="write the masks here, not to a temp folder")
    t.add_argument("-q", "--quiet", action="store_true")
    t.set_defaults(fn=cmd_take)
