"""Shared fixtures: live hullskel servers on 127.0.0.1 (subprocess, free port, temp data dir).

``fake_server`` runs the real service (spawned process pool, SQLite, HTTP) with
``tests/service_fakes.fake_job`` as the job function, so service tests are fast and
deterministic; ``real_server`` runs the real pipeline and is skipped until it exists.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

from hullskel.service.demo import LocalServer  # noqa: E402
from service_fakes import box_rig, box_silhouettes, write_box_capture  # noqa: E402

FAKE_ENV = {
    "HULLSKEL_JOB_FN": "service_fakes:fake_job",
    "HULLSKEL_MAX_QUEUE": "8",
    "HULLSKEL_MAX_BODY_BYTES": str(2 * 1024 * 1024),
    "HULLSKEL_LOG_JSON": "true",
    # stop at once on SIGTERM, as before the drain (tests/service/test_service_durability.py
    # tests the drain with its own values): a fake job left held must not slow teardown
    "HULLSKEL_DRAIN_S": "0",
    "PYTHONPATH": str(TESTS),  # the fake job functions; hullskel itself is installed
}
PIPELINE_MODULES = (
    "hullskel.worker.hull.carve",
    "hullskel.worker.curve.field",
    "hullskel.worker.curve.streamlines",
    "hullskel.worker.rigid.skeleton",
    "hullskel.worker.synthetic.body",
)


def pipeline_available() -> bool:
    return all(importlib.util.find_spec(m) is not None for m in PIPELINE_MODULES)


def start_fake_server(data_dir: Path, **env: str) -> LocalServer:
    return LocalServer(data_dir, workers=1, env={**FAKE_ENV, **env}).start(ready_timeout=120)


@pytest.fixture(scope="session")
def fake_server(tmp_path_factory):
    server = start_fake_server(tmp_path_factory.mktemp("fake-server"))
    yield server
    server.stop()


@pytest.fixture(scope="session")
def real_server(tmp_path_factory):
    if not pipeline_available():
        pytest.skip(
            "the numerical pipeline (hullskel.worker.hull.carve/field/streamlines/rigid/synthetic) "
            "is not complete yet"
        )
    server = LocalServer(
        tmp_path_factory.mktemp("real-server"),
        workers=1,
        env={
            # one Numba cache across runs: compiling costs ~30 s on 2 cores
            "NUMBA_CACHE_DIR": str(ROOT / ".pytest_cache" / "numba")
        },
    ).start(ready_timeout=400)
    yield server
    server.stop()


@pytest.fixture(scope="session")
def rig() -> dict:
    return box_rig()


@pytest.fixture(scope="session")
def pngs(rig) -> dict[str, bytes]:
    return box_silhouettes(rig)


@pytest.fixture(scope="session")
def box_capture(tmp_path_factory) -> Path:
    return write_box_capture(tmp_path_factory.mktemp("capture"))


def read_sse(http, path: str, timeout: float = 30.0):
    """(response, events) of a Server-Sent Events stream, parsed as an EventSource would
    (a blank line ends an event); each event has ``event``, ``id``, ``data`` (JSON), ``at`` (s)."""
    import json
    import time

    events, current = [], {}
    t0 = time.monotonic()
    with http.stream("GET", path, timeout=timeout) as r:
        if r.status_code != 200:
            r.read()
            return r, []
        for line in r.iter_lines():
            if line == "":
                if "data" in current:
                    events.append(
                        {
                            "event": current.get("event", "message"),
                            "id": current.get("id"),
                            "data": json.loads(current["data"]),
                            "at": time.monotonic() - t0,
                        }
                    )
                current = {}
            elif not line.startswith(":"):
                key, _, value = line.partition(":")
                current[key] = value[1:] if value.startswith(" ") else value
    return r, events
