"""``hullskel run``: one frame in this process, no service."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hullskel.service.cli.common import (
    KEYPOINTS_FILE,
    die,
    load_json_file,
    silhouette_pngs,
    write_json,
)

# --------------------------------------------------------------------------- run


def cmd_run(args: argparse.Namespace) -> int:
    """One frame in this process: decode, hullskel.worker.pipeline.run_job, write the Result JSON."""
    from hullskel.worker.params import InputError, PipelineError
    from hullskel.worker.pipeline import run_job

    rig = load_json_file(args.rig, "rig")
    params = load_json_file(args.params, "params") or {}
    if not isinstance(rig, dict) or not isinstance(params, dict):
        return die("the rig and params files must hold JSON objects")
    # a folder that `hullskel segment` wrote holds the frame's 2-D keypoints too
    kp = Path(args.silhouettes) / KEYPOINTS_FILE
    if "keypoints" not in params and kp.is_file():
        params = {**params, "keypoints": load_json_file(str(kp), "keypoints")}
    payload: dict[str, Any] = {
        "kind": params.get("kind", "full"),
        "rig": rig,
        "params": params,
        "silhouettes": silhouette_pngs(args.silhouettes, rig),
        "want_volume": bool(args.volume),
        "want_preview": bool(args.preview),
    }

    def progress(stage: str, fraction: float) -> None:
        if not args.quiet:
            print(f"  {stage:<9} {fraction:4.0%}", file=sys.stderr)

    try:
        result = run_job(payload, progress=progress)
    except InputError as exc:
        return die(f"invalid input at {'.'.join(map(str, exc.loc)) or exc.step}: {exc.detail}")
    except PipelineError as exc:
        return die(f"{exc.step}: {exc.detail}", 1)
    npz = result.pop("volume_npz", None)
    png = result.pop("preview_png", None)
    if args.preview:
        if png is None:
            return die(
                "no preview: "
                + "; ".join(w for w in result.get("warnings", []) if w.startswith("no preview")),
                1,
            )
        Path(args.preview).parent.mkdir(parents=True, exist_ok=True)
        Path(args.preview).write_bytes(png)
    if args.volume:
        if npz is None:
            return die("the pipeline returned no volume", 1)
        Path(args.volume).parent.mkdir(parents=True, exist_ok=True)
        Path(args.volume).write_bytes(npz)
    write_json(args.out, result)
    if not args.quiet:
        total = result.get("timings_ms", {}).get("total")
        print(
            f"wrote {args.out}"
            + (f" and {args.volume}" if args.volume else "")
            + (f" and {args.preview}" if args.preview else "")
            + (f" ({total:.0f} ms)" if isinstance(total, int | float) else ""),
            file=sys.stderr,
        )
    return 0


def add_parser(sub: Any) -> None:
    r = sub.add_parser("run", help="one frame in this process")
    r.add_argument("--rig", required=True, help="rig JSON (API.md)")
    r.add_argument(
        "--silhouettes",
        required=True,
        help="folder of <camera name>.png (and keypoints.json, used as params.keypoints)",
    )
    r.add_argument("--params", help="params JSON")
    r.add_argument("--out", required=True, help="where to write the Result JSON")
    r.add_argument("--volume", help="also write the carved volume (.npz)")
    r.add_argument("--preview", help="also write a preview picture (.png)")
    r.add_argument("-q", "--quiet", action="store_true")
    r.set_defaults(fn=cmd_run)
