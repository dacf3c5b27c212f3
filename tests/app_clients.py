"""An in-process app (threads for workers) behind Starlette's TestClient, for the tests that
throw many requests at the API without a live server."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from hullskel.service.app import create_app
from hullskel.service.settings import Settings
from hullskel.worker.executors.thread import ThreadExecutor
from waits import until


@contextlib.contextmanager
def thread_app_client(data_dir: Path, job_fn: str, **settings: Any) -> Iterator[TestClient]:
    """The app on ``data_dir`` with one thread worker running ``job_fn``, ready; server
    exceptions come back as responses (a 500 is what the tests look for)."""
    s = Settings(data_dir=data_dir, workers=1, job_fn=job_fn, min_free_bytes=0, **settings)
    app = create_app(s, executor=ThreadExecutor(1, data_dir, job_fn))
    with TestClient(app, raise_server_exceptions=False) as client:
        until(lambda: client.get("/readyz").status_code == 200, what="ready")
        yield client


PROBLEM = "application/problem+json"


def problem(r, status: int, *words: str, loc: list | None = None) -> dict:
    """The problem+json body of ``r``, checked: its status, every word somewhere in it, and
    an error whose ``loc`` starts with ``loc``."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    for w in words:
        assert w in json.dumps(body), (w, body)
    if loc is not None:
        assert any(e["loc"][: len(loc)] == loc for e in body["errors"]), body
    return body


def done(client: TestClient, job_id: str, timeout: float = 300) -> dict:
    """The job once it has ended (long-polls of 10 s), or AssertionError after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}", params={"wait": 10}).json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
    raise AssertionError(f"job {job_id} not done after {timeout} s")
