"""``hullskel run | serve | submit | take | export | rig``: frames in-process, the service, clients.

Exit codes: 0 done, 1 the job/frame failed, 2 bad input or a refused request.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _load_json(path: str | None, what: str) -> Any:
    if path is None:
        return None
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(_die(f"cannot read {what} {path}: {exc}")) from None


def _die(msg: str, code: int = 2) -> int:
    print(f"hullskel: error: {msg}", file=sys.stderr)
    return code


def _silhouette_pngs(folder: str, rig: dict) -> dict[str, bytes]:
    """``<camera>.png`` for each camera of the rig (missing ones are left to the pipeline to name)."""
    d = Path(folder)
    if not d.is_dir():
        raise SystemExit(_die(f"--silhouettes {folder} is not a folder"))
    names = [c.get("name") for c in rig.get("cameras", []) if isinstance(c, dict)]
    return {n: (d / f"{n}.png").read_bytes() for n in names
            if isinstance(n, str) and (d / f"{n}.png").is_file()}


def _write_json(path: str, obj: Any) -> None:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(obj, indent=2) + "\n")


# --------------------------------------------------------------------------- run


def cmd_run(args: argparse.Namespace) -> int:
    """One frame in this process: decode, worker.pipeline.run_job, write the Result JSON."""
    from worker.pipeline import InputError, PipelineError, run_job

    rig = _load_json(args.rig, "rig")
    params = _load_json(args.params, "params") or {}
    if not isinstance(rig, dict) or not isinstance(params, dict):
        return _die("the rig and params files must hold JSON objects")
    payload: dict[str, Any] = {"kind": params.get("kind", "full"), "rig": rig, "params": params,
                               "silhouettes": _silhouette_pngs(args.silhouettes, rig),
                               "want_volume": bool(args.volume),
                               "want_preview": bool(args.preview)}

    def progress(stage: str, fraction: float) -> None:
        if not args.quiet:
            print(f"  {stage:<9} {fraction:4.0%}", file=sys.stderr)

    try:
        result = run_job(payload, progress=progress)
    except InputError as exc:
        return _die(f"invalid input at {'.'.join(map(str, exc.loc)) or exc.step}: {exc.detail}")
    except PipelineError as exc:
        return _die(f"{exc.step}: {exc.detail}", 1)
    npz = result.pop("volume_npz", None)
    png = result.pop("preview_png", None)
    if args.preview:
        if png is None:
            return _die("no preview: " + "; ".join(w for w in result.get("warnings", [])
                                                   if w.startswith("no preview")), 1)
        Path(args.preview).parent.mkdir(parents=True, exist_ok=True)
        Path(args.preview).write_bytes(png)
    if args.volume:
        if npz is None:
            return _die("the pipeline returned no volume", 1)
        Path(args.volume).parent.mkdir(parents=True, exist_ok=True)
        Path(args.volume).write_bytes(npz)
    _write_json(args.out, result)
    if not args.quiet:
        total = result.get("timings_ms", {}).get("total")
        print(f"wrote {args.out}" + (f" and {args.volume}" if args.volume else "")
              + (f" and {args.preview}" if args.preview else "")
              + (f" ({total:.0f} ms)" if isinstance(total, int | float) else ""), file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- serve


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.app import configure_logging, create_app
    from service.settings import Settings

    flags = {"host": args.host, "port": args.port, "data_dir": args.data_dir,
             "workers": args.workers, "executor": args.executor, "max_queue": args.max_queue,
             "dask_address": args.dask_address,
             "log_level": args.log_level}
    settings = Settings(**{k: v for k, v in flags.items() if v is not None})
    configure_logging(settings)
    app = create_app(settings)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=settings.log_level,
                access_log=False, timeout_graceful_shutdown=5)
    return 0


# --------------------------------------------------------------------------- submit


def cmd_submit(args: argparse.Namespace) -> int:
    from service.client import APIError, Client, WaitTimeout

    rig = _load_json(args.rig, "rig")
    params = _load_json(args.params, "params")
    if not isinstance(rig, dict):
        return _die("the rig file must hold a JSON object")
    pngs = _silhouette_pngs(args.silhouettes, rig)
    wait = args.wait or args.out is not None
    with Client(args.url, api_key=args.api_key, timeout=args.http_timeout) as client:
        try:
            job = client.submit(rig=rig, silhouettes=pngs, params=params, kind=args.kind,
                                idempotency_key=args.idempotency_key)
            print(f"submitted {job.id} ({job.status})", file=sys.stderr)
            if not wait:
                print(job.model_dump_json(indent=2))
                return 0
            job = client.wait(job.id, timeout=args.timeout)
            if job.status != "succeeded":
                print(job.model_dump_json(indent=2))
                detail = job.error.detail if job.error else job.status
                return _die(f"job {job.id} {job.status}: {detail}", 1)
            result = client.result(job.id).model_dump(exclude_none=True)
        except WaitTimeout as exc:
            return _die(str(exc), 1)
        except APIError as exc:
            for e in exc.errors:
                print(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}", file=sys.stderr)
            return _die(str(exc))
    if args.out:
        _write_json(args.out, result)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(json.dumps(result, indent=2))
    return 0


# --------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hullskel", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="one frame in this process")
    r.add_argument("--rig", required=True, help="rig JSON (API.md)")
    r.add_argument("--silhouettes", required=True, help="folder of <camera name>.png")
    r.add_argument("--params", help="params JSON")
    r.add_argument("--out", required=True, help="where to write the Result JSON")
    r.add_argument("--volume", help="also write the carved volume (.npz)")
    r.add_argument("--preview", help="also write a preview picture (.png)")
    r.add_argument("-q", "--quiet", action="store_true")
    r.set_defaults(fn=cmd_run)

    s = sub.add_parser("serve", help="run the HTTP service (settings also from HULLSKEL_*)")
    s.add_argument("--host")
    s.add_argument("--port", type=int)
    s.add_argument("--data-dir")
    s.add_argument("--workers", type=int, help="worker processes (default: cores)")
    s.add_argument("--executor", choices=("process", "thread", "dask"))
    s.add_argument("--dask-address", help="Dask scheduler for --executor dask (tcp://host:8786)")
    s.add_argument("--max-queue", type=int)
    s.add_argument("--log-level")
    s.set_defaults(fn=cmd_serve)

    c = sub.add_parser("submit", help="send one frame to a running service")
    c.add_argument("--url", default="http://127.0.0.1:8000")
    c.add_argument("--rig", required=True)
    c.add_argument("--silhouettes", required=True, help="folder of <camera name>.png")
    c.add_argument("--params")
    c.add_argument("--kind", choices=("full", "carve", "skeleton"))
    c.add_argument("--wait", action="store_true", help="wait for the job to end")
    c.add_argument("--timeout", type=float, default=600.0, help="seconds to wait")
    c.add_argument("--out", help="write the Result JSON here (implies --wait)")
    c.add_argument("--api-key")
    c.add_argument("--idempotency-key")
    c.add_argument("--http-timeout", type=float, default=30.0)
    c.set_defaults(fn=cmd_submit)

    from service.cli_extra import add_commands

    add_commands(sub)  # rig convert, export, take
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except SystemExit as exc:
        return int(exc.code or 0)


if __name__ == "__main__":
    sys.exit(main())
