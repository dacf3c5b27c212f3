"""``hullskel rig convert | export | take``: calibration import, track export, sequences.

Exit codes as ``service.cli``: 0 done, 1 the work failed, 2 bad input or a refused request.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

EXPORT_FORMATS = ("bvh", "trc", "csv", "json")


def _die(msg: str, code: int = 2) -> int:
    print(f"hullskel: error: {msg}", file=sys.stderr)
    return code


def _write(path: str | None, text: str) -> None:
    if path in (None, "-"):
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
        return
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}", file=sys.stderr)


def _up(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        up = [float(v) for v in text.split(",")]
    except ValueError:
        up = []
    if len(up) != 3:
        raise SystemExit(_die(f"--up must be 3 numbers like 0,0,1, got {text!r}"))
    return up


# --------------------------------------------------------------------------- rig convert


def _read_inputs(paths: list[str]) -> tuple[Any, str | None]:
    """One file: (bytes, its name); a folder or several files: ({file name: bytes}, None)."""
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += sorted(f for f in p.iterdir() if f.is_file() and not f.name.startswith("."))
        elif p.is_file():
            files.append(p)
        else:
            raise SystemExit(_die(f"no such file or folder: {p}"))
    if not files:
        raise SystemExit(_die("no calibration files given"))
    if len(files) == 1 and not Path(paths[0]).is_dir():
        return files[0].read_bytes(), files[0].name
    return {f.name: f.read_bytes() for f in files}, None


def cmd_rig_convert(args: argparse.Namespace) -> int:
    """Read a calibration (``worker.calibration.load_calibration``) and write it as ``--to``."""
    from worker.calibration import dump_calibration, load_calibration
    from worker.camera import RigError

    data, name = _read_inputs(args.inputs)
    size = None
    if args.size:
        try:
            w, h = (int(v) for v in args.size.lower().split("x"))
            size = (w, h)
        except ValueError:
            return _die(f"--size must be WIDTHxHEIGHT, got {args.size!r}")
    try:
        rig = load_calibration(data, args.format, name_hint=name, units=args.units,
                               source_units=args.source_units, up=_up(args.up), image_size=size)
        text = dump_calibration(rig, args.to, units=args.out_units)
    except RigError as exc:
        for e in exc.errors:
            print(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}", file=sys.stderr)
        return _die("cannot convert the calibration")
    _write(args.out, text)
    if not args.quiet:
        print(f"{len(rig['cameras'])} cameras, {rig['units']}", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- export


def _client(url: str, api_key: str | None, timeout: float):
    import httpx

    headers = {"X-API-Key": api_key} if api_key else {}
    return httpx.Client(base_url=url, headers=headers, timeout=timeout)


def _problem(r: Any) -> int:
    try:
        body = r.json()
        for e in body.get("errors") or []:
            print(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}", file=sys.stderr)
        msg = f"{r.status_code} {body.get('title', '')}: {body.get('detail', '')}"
    except ValueError:
        msg = f"{r.status_code}: {r.text[:200]}"
    return _die(msg, 1 if r.status_code == 409 else 2)


def cmd_export(args: argparse.Namespace) -> int:
    """Result JSON files (one per frame, in order) or a server's take -> BVH/TRC/CSV/JSON."""
    from worker.export import ExportError, export_tracks, frames_from_results

    fmt = args.to or (Path(args.out).suffix.lstrip(".").lower() if args.out else "")
    if fmt not in EXPORT_FORMATS:
        return _die(f"--to must be one of {', '.join(EXPORT_FORMATS)}")
    if args.take:
        query: dict[str, Any] = {"format": fmt, "filter": str(not args.no_filter).lower(),
                                 "y_up": str(args.y_up).lower()}
        if args.out_units:
            query["out_units"] = args.out_units
        with _client(args.url, args.api_key, args.http_timeout) as http:
            r = http.get(f"/v1/takes/{args.take}/export", params=query)
        if r.status_code != 200:
            return _problem(r)
        _write(args.out, r.text)
        return 0
    if not args.results:
        return _die("give Result JSON files, or --take ID (with --url)")
    results = []
    for path in args.results:
        try:
            doc = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            return _die(f"cannot read {path}: {exc}")
        results.append(doc.get("result", doc) if isinstance(doc, dict) else None)
    units, up = args.units, _up(args.up)
    if args.rig:
        try:
            rig = json.loads(Path(args.rig).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            return _die(f"cannot read rig {args.rig}: {exc}")
        units, up = units or rig.get("units", "mm"), up or rig.get("up")
    kw: dict[str, Any] = {"units": units or "mm"}
    if args.out_units:
        kw["out_units"] = args.out_units
    if fmt in ("bvh", "trc", "json"):
        kw["up"] = up or [0.0, 0.0, 1.0]
    if fmt == "trc":
        kw["y_up"] = args.y_up
    try:
        frames = frames_from_results(results)
        if args.filter:
            from worker.tracks import butterworth_filter, consistent_left_right

            frames, _ = consistent_left_right(frames)
            frames = butterworth_filter(frames, args.fps, args.cutoff, args.order)
        text = export_tracks(frames, args.fps, fmt, **kw)
    except (ExportError, ValueError) as exc:
        return _die(str(exc))
    _write(args.out, text)
    return 0


# --------------------------------------------------------------------------- take


def cmd_take(args: argparse.Namespace) -> int:
    """Send a folder per frame (``<camera>.png`` each) as a take, with a progress bar."""
    from service.progress import ProgressBar

    frames = [Path(p) for p in args.frames]
    bad = [str(p) for p in frames if not p.is_dir()]
    if bad:
        return _die(f"not a folder: {', '.join(bad)}")
    body: dict[str, Any] = {"fps": args.fps, "hold_segment_lengths": args.hold}
    if args.rig_id:
        body["rig_id"] = args.rig_id
    else:
        try:
            body["rig"] = json.loads(Path(args.rig).read_text())
        except (OSError, json.JSONDecodeError, TypeError) as exc:
            return _die(f"cannot read rig {args.rig}: {exc}")
    if args.params:
        body["params"] = json.loads(Path(args.params).read_text())
    if args.no_filter:
        body["filter"] = False
    elif args.cutoff is not None:
        body["filter"] = {"cutoff_hz": args.cutoff}
    from service.client import APIError, Client

    try:
        with Client(args.url, api_key=args.api_key, timeout=args.http_timeout) as hs:
            take = hs.create_take(**body)
            print(f"take {take.id}", file=sys.stderr)
            with ProgressBar(len(frames), "sent", enabled=not args.quiet) as bar:
                for i, folder in enumerate(frames):
                    pngs = {p.stem: p.read_bytes() for p in sorted(folder.glob("*.png"))}
                    # a full queue (429) is waited out as the server says, by the SDK
                    hs.add_frame(take.id, silhouettes=pngs, index=i,
                                 idempotency_key=f"{take.id}-{i}")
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
                return _die(f"take {take.id} not done after {args.timeout} s", 1)
            if args.export:
                fmt = Path(args.export).suffix.lstrip(".").lower()
                if fmt not in EXPORT_FORMATS:
                    return _die(f"--export needs a .bvh, .trc, .csv or .json name, got {args.export}")
                _write(args.export, hs.export_take(take.id, fmt))
    except APIError as exc:
        for e in exc.errors:
            print(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}", file=sys.stderr)
        return _die(str(exc), 1 if exc.status == 409 else 2)
    view = take.model_dump()
    print(json.dumps({k: view[k] for k in ("id", "counts", "segment_lengths", "links")}, indent=2))
    return 1 if take.counts["succeeded"] == 0 else 0


# --------------------------------------------------------------------------- parsers


def add_commands(sub: Any) -> None:
    """Register ``rig``, ``export`` and ``take`` on the ``hullskel`` subparsers."""
    from worker.calibration import FORMATS

    rig = sub.add_parser("rig", help="calibrations: convert from other tools")
    rsub = rig.add_subparsers(dest="rig_command", required=True)
    c = rsub.add_parser("convert", help="aniposelib/Pose2Sim TOML, OpenCV YAML, .pa, .qca -> rig")
    c.add_argument("inputs", nargs="+", help="calibration file(s) or a folder of them")
    c.add_argument("--format", choices=FORMATS, help="default: sniffed from the content")
    c.add_argument("--to", default="json", choices=("json", "aniposelib", "pose2sim", "opencv_yaml"))
    c.add_argument("--units", default="mm", help="units of the converted rig (mm, cm, dm, m)")
    c.add_argument("--source-units", help="units the file holds (default: the format's own)")
    c.add_argument("--out-units", help="units written by --to (TOML default m)")
    c.add_argument("--up", help="the rig's up vector, e.g. 0,1,0 (default 0,0,1)")
    c.add_argument("--size", help="WIDTHxHEIGHT for projection matrices (.pa)")
    c.add_argument("--out", help="output file (default: stdout)")
    c.add_argument("-q", "--quiet", action="store_true")
    c.set_defaults(fn=cmd_rig_convert)

    e = sub.add_parser("export", help="joint tracks as BVH, TRC, CSV or JSON")
    e.add_argument("results", nargs="*", help="Result JSON files, one per frame, in order")
    e.add_argument("--to", choices=EXPORT_FORMATS, help="default: from --out's extension")
    e.add_argument("--fps", type=float, default=30.0)
    e.add_argument("--rig", help="rig JSON: units and up of the results")
    e.add_argument("--units", help="units of the results (default the rig's, else mm)")
    e.add_argument("--up", help="the rig's up (default the rig's, else 0,0,1)")
    e.add_argument("--out-units", help="units in the file (BVH/TRC default m)")
    e.add_argument("--y-up", action="store_true", help="TRC: OpenSim Y-up axes")
    e.add_argument("--filter", action="store_true",
                   help="left/right consistency + Butterworth (local results only)")
    e.add_argument("--cutoff", type=float, default=6.0, help="Butterworth cutoff, Hz")
    e.add_argument("--order", type=int, default=4, help="Butterworth order (zero-phase, even)")
    e.add_argument("--take", help="export a server's take instead (with --url)")
    e.add_argument("--no-filter", action="store_true", help="--take: skip the take's filter")
    e.add_argument("--url", default="http://127.0.0.1:8000")
    e.add_argument("--api-key")
    e.add_argument("--http-timeout", type=float, default=60.0)
    e.add_argument("--out", help="output file (default: stdout)")
    e.set_defaults(fn=cmd_export)

    t = sub.add_parser("take", help="send a sequence (a folder per frame) to a running service")
    t.add_argument("frames", nargs="+", help="frame folders of <camera>.png, in order")
    t.add_argument("--url", default="http://127.0.0.1:8000")
    g = t.add_mutually_exclusive_group(required=True)
    g.add_argument("--rig", help="rig JSON")
    g.add_argument("--rig-id", help="a registered rig")
    t.add_argument("--params", help="params JSON for every frame")
    t.add_argument("--fps", type=float, default=30.0)
    t.add_argument("--hold", type=int, default=3, help="good frames after which segment "
                   "lengths are held (0: never)")
    t.add_argument("--cutoff", type=float, help="Butterworth cutoff, Hz (default 6)")
    t.add_argument("--no-filter", action="store_true")
    t.add_argument("--export", help="write the take's tracks here (.bvh, .trc, .csv, .json)")
    t.add_argument("--timeout", type=float, default=3600.0, help="seconds to wait for the frames")
    t.add_argument("--api-key")
    t.add_argument("--http-timeout", type=float, default=60.0)
    t.add_argument("-q", "--quiet", action="store_true")
    t.set_defaults(fn=cmd_take)
