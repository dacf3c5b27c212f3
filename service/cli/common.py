"""What the command modules share: reading inputs, writing outputs, dying with an exit code.

Exit codes: 0 done, 1 the job/frame failed, 2 bad input or a refused request.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

EXPORT_FORMATS = ("bvh", "trc", "csv", "json")
#: A frame folder's 2-D keypoints (``params.keypoints``' format), beside its masks: written
#: by ``hullskel segment``, sent by ``hullskel run`` and ``hullskel take``.
KEYPOINTS_FILE = "keypoints.json"


def load_json_file(path: str | None, what: str) -> Any:
    if path is None:
        return None
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(die(f"cannot read {what} {path}: {exc}")) from None


def die(msg: str, code: int = 2) -> int:
    print(f"hullskel: error: {msg}", file=sys.stderr)
    return code


def silhouette_pngs(folder: str, rig: dict) -> dict[str, bytes]:
    """``<camera>.png`` for each camera of the rig (missing ones are left to the pipeline to name)."""
    d = Path(folder)
    if not d.is_dir():
        raise SystemExit(die(f"--silhouettes {folder} is not a folder"))
    names = [c.get("name") for c in rig.get("cameras", []) if isinstance(c, dict)]
    return {
        n: (d / f"{n}.png").read_bytes()
        for n in names
        if isinstance(n, str) and (d / f"{n}.png").is_file()
    }


def write_json(path: str, obj: Any) -> None:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(obj, indent=2) + "\n")


def write_text(path: str | None, text: str) -> None:
    if path in (None, "-"):
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
        return
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}", file=sys.stderr)


def parse_up(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        up = [float(v) for v in text.split(",")]
    except ValueError:
        up = []
    if len(up) != 3:
        raise SystemExit(die(f"--up must be 3 numbers like 0,0,1, got {text!r}"))
    return up


# --------------------------------------------------------------------------- export


def http_client(url: str, api_key: str | None, timeout: float):
    import httpx

    headers = {"X-API-Key": api_key} if api_key else {}
    return httpx.Client(base_url=url, headers=headers, timeout=timeout)


def problem_exit(r: Any) -> int:
    try:
        body = r.json()
        for e in body.get("errors") or []:
            print(f"  {'.'.join(map(str, e['loc']))}: {e['msg']}", file=sys.stderr)
        msg = f"{r.status_code} {body.get('title', '')}: {body.get('detail', '')}"
    except ValueError:
        msg = f"{r.status_code}: {r.text[:200]}"
    return die(msg, 1 if r.status_code == 409 else 2)
