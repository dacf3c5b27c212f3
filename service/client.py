"""Python SDK: ``Client`` and ``AsyncClient`` over httpx, sharing one request-building core.

>>> with Client("http://127.0.0.1:8000") as hs:
...     job = hs.submit_capture("worker/data/sample")
...     result = hs.result(hs.wait(job.id).id)

Both retry with exponential backoff and full jitter on 429, 5xx and connection errors,
honouring ``Retry-After``; ``submit`` sends an ``Idempotency-Key`` (generated when not
given) so a retried submission never makes a second job.  Every failure is an
:class:`APIError` subclass carrying the server's problem object.
"""

from __future__ import annotations

import asyncio
import io
import json
import random
import time
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import httpx

from service.models import TERMINAL, Job, JobList, Problem, Result, RigOut, Take, TakeFrame, Tracks

__all__ = ["Client", "AsyncClient", "APIError", "BadRequest", "Unauthorized", "Forbidden",
           "NotFound", "Conflict", "PayloadTooLarge", "UnsupportedMediaType", "InvalidInput",
           "RateLimited", "ServerError", "APIConnectionError", "JobFailed", "WaitTimeout"]


# --------------------------------------------------------------------------- errors


class APIError(Exception):
    """A request the server (or the network) refused; ``problem`` is its RFC 9457 body."""

    def __init__(self, status: int, problem: Problem, headers: Mapping[str, str] | None = None):
        self.status = status
        self.problem = problem
        self.headers = dict(headers or {})
        msg = f"{status} {problem.title}"
        if problem.detail:
            msg += f": {problem.detail}"
        super().__init__(msg)

    @property
    def errors(self) -> list[dict]:
        return [e.model_dump() for e in (self.problem.errors or [])]


class BadRequest(APIError): ...
class Unauthorized(APIError): ...
class Forbidden(APIError): ...
class NotFound(APIError): ...
class Conflict(APIError): ...
class PayloadTooLarge(APIError): ...
class UnsupportedMediaType(APIError): ...
class InvalidInput(APIError): ...
class RateLimited(APIError): ...
class ServerError(APIError): ...
class APIConnectionError(APIError): ...


class JobFailed(APIError):
    """The job ended ``failed`` (or ``cancelled``); ``job`` is its final state."""

    def __init__(self, job: Job):
        self.job = job
        problem = job.error or Problem(title=f"Job {job.status}", status=409,
                                       detail=f"job {job.id} is {job.status}")
        super().__init__(problem.status, problem)


class WaitTimeout(TimeoutError):
    def __init__(self, job: Job | None, timeout: float, what: str | None = None):
        self.job = job
        what = what or f"job {job.id if job else '?'}"
        super().__init__(f"{what} not done after {timeout} s")


_BY_STATUS: dict[int, type[APIError]] = {
    400: BadRequest, 401: Unauthorized, 403: Forbidden, 404: NotFound, 409: Conflict,
    413: PayloadTooLarge, 415: UnsupportedMediaType, 422: InvalidInput, 429: RateLimited,
}
RETRY_STATUS = {429, 500, 502, 503, 504}


# --------------------------------------------------------------------------- inputs


def png_bytes(value: Any) -> bytes:
    """PNG bytes from bytes, a path, or a 2-D array (nonzero = foreground).

    Arrays go as 1-bit PNGs: quicker to encode here and to decode in the worker than 8-bit
    ones (an eighth of the bytes to inflate), for about the same upload size.
    """
    if isinstance(value, bytes | bytearray | memoryview):
        return bytes(value)
    if isinstance(value, str | Path):
        return Path(value).read_bytes()
    if hasattr(value, "shape"):
        import cv2
        import numpy as np

        arr = np.asarray(value)
        if arr.ndim != 2:
            raise ValueError(f"a silhouette array must be 2-D (h, w), got shape {arr.shape}")
        ok, buf = cv2.imencode(".png", (arr != 0).astype(np.uint8) * 255,
                               [cv2.IMWRITE_PNG_BILEVEL, 1])
        if not ok:
            raise ValueError("could not encode the silhouette as PNG")
        return buf.tobytes()
    raise TypeError(f"cannot make a PNG from {type(value).__name__}")


def volume_bytes(value: Any) -> bytes:
    """.npz bytes from bytes, a path, or ``(occupancy, origin, voxel_size)``."""
    if isinstance(value, bytes | bytearray | memoryview):
        return bytes(value)
    if isinstance(value, str | Path):
        return Path(value).read_bytes()
    import numpy as np

    occupancy, origin, voxel_size = value
    buf = io.BytesIO()
    np.savez_compressed(buf, occupancy=np.asarray(occupancy, bool),
                        origin=np.asarray(origin, float), voxel_size=np.float64(voxel_size))
    return buf.getvalue()


def read_capture(directory: str | Path) -> tuple[dict, dict[str, bytes]]:
    """(rig dict, {camera: PNG bytes}) from a capture folder: rig.json + <camera>.png."""
    folder = Path(directory)
    rig = json.loads((folder / "rig.json").read_text())
    names = {c.get("name") for c in rig.get("cameras", []) if isinstance(c, dict)}
    pngs = {p.stem: p.read_bytes() for p in sorted(folder.glob("*.png")) if p.stem in names}
    return rig, pngs


# --------------------------------------------------------------------------- core


class _Core:
    """Request building, response parsing and the retry policy; no I/O."""

    def __init__(self, base_url: str, api_key: str | None, timeout: float, max_retries: int,
                 backoff: float, max_backoff: float):
        self.base_url = base_url.rstrip("/")
        self.timeout = timeout
        self.max_retries = max_retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        self.headers = {"User-Agent": "hullskel-sdk/1", "Accept": "application/json"}
        if api_key:
            self.headers["Authorization"] = f"Bearer {api_key}"

    def submit_request(self, *, rig: Any = None, rig_id: str | None = None,
                       silhouettes: Mapping[str, Any] | None = None, params: dict | None = None,
                       kind: str | None = None, volume: Any = None,
                       volume_job_id: str | None = None,
                       idempotency_key: str | None = None) -> dict[str, Any]:
        """httpx keyword arguments for ``POST /v1/jobs`` (multipart, what a rig sends)."""
        params = dict(params or {})
        if kind is not None:
            params["kind"] = kind
        data: dict[str, str] = {}
        if rig_id is not None:
            data["rig_id"] = rig_id
        if rig is not None:
            if isinstance(rig, str | Path):
                rig = json.loads(Path(rig).read_text())
            data["rig"] = json.dumps(rig)
        if params:
            data["params"] = json.dumps(params)
        if volume_job_id is not None:
            data["volume_job_id"] = volume_job_id
        files = [("silhouette", (f"{name}.png", png_bytes(v), "image/png"))
                 for name, v in (silhouettes or {}).items()]
        if volume is not None:
            files.append(("volume", ("volume.npz", volume_bytes(volume), "application/octet-stream")))
        headers = {"Idempotency-Key": idempotency_key or uuid.uuid4().hex}
        if not files:  # nothing to upload (a skeleton job from a carve job): JSON body
            body: dict[str, Any] = {k: v for k, v in data.items() if k not in ("rig", "params")}
            if rig is not None:
                body["rig"] = rig
            if params:
                body["params"] = params
            return {"method": "POST", "url": "/v1/jobs", "json": body, "headers": headers}
        return {"method": "POST", "url": "/v1/jobs", "data": data, "files": files,
                "headers": headers}

    @staticmethod
    def take_request(*, rig: Any = None, rig_id: str | None = None, params: dict | None = None,
                     fps: float | None = None, filter: bool | dict | None = None,
                     hold_segment_lengths: int | None = None) -> dict[str, Any]:
        """httpx keyword arguments for ``POST /v1/takes``."""
        if isinstance(rig, str | Path):
            rig = json.loads(Path(rig).read_text())
        body = {k: v for k, v in {"rig": rig, "rig_id": rig_id, "params": params, "fps": fps,
                                  "filter": filter,
                                  "hold_segment_lengths": hold_segment_lengths}.items()
                if v is not None}
        return {"method": "POST", "url": "/v1/takes", "json": body}

    def frame_request(self, take_id: str, *, silhouettes: Mapping[str, Any],
                      index: int | None = None, timestamp: float | None = None,
                      params: dict | None = None,
                      idempotency_key: str | None = None) -> dict[str, Any]:
        """httpx keyword arguments for ``POST /v1/takes/{id}/frames`` (multipart)."""
        req = self.submit_request(silhouettes=silhouettes, params=params,
                                  idempotency_key=idempotency_key)
        if index is not None:
            req["data"]["index"] = str(int(index))
        if timestamp is not None:
            req["data"]["timestamp"] = repr(float(timestamp))
        req["url"] = f"/v1/takes/{take_id}/frames"
        return req

    @staticmethod
    def export_params(format: str, filter: bool, out_units: str | None,
                      y_up: bool) -> dict[str, str]:
        query = {"format": format, "filter": str(bool(filter)).lower(),
                 "y_up": str(bool(y_up)).lower()}
        if out_units:
            query["out_units"] = out_units
        return query

    @staticmethod
    def sse_event(fields: dict[str, str]) -> dict[str, Any] | None:
        """One parsed Server-Sent Event (``event``, ``id``, ``data`` as JSON), None if empty."""
        if "data" not in fields:
            return None
        try:
            data: Any = json.loads(fields["data"])
        except ValueError:
            data = fields["data"]
        return {"event": fields.get("event", "message"), "id": fields.get("id"), "data": data}

    @staticmethod
    def sse_line(line: str, fields: dict[str, str]) -> bool:
        """Add one line of a stream to ``fields``; True when it ends an event (a blank line)."""
        if line == "":
            return True
        if not line.startswith(":"):  # ':' starts a comment (keep-alive)
            key, _, value = line.partition(":")
            fields[key] = value[1:] if value.startswith(" ") else value
        return False

    def delay(self, attempt: int, response: httpx.Response | None) -> float:
        """Full-jitter exponential backoff, never shorter than the server's Retry-After."""
        cap = min(self.max_backoff, self.backoff * 2 ** attempt)
        wait = random.uniform(0, cap)
        if response is not None:
            try:
                wait = max(wait, float(response.headers.get("Retry-After", 0)))
            except ValueError:
                pass
        return min(wait, max(self.max_backoff, 60.0))

    def retryable(self, method: str, idempotent: bool, response: httpx.Response | None,
                  exc: Exception | None) -> bool:
        if exc is not None:
            # A request that never connected is always safe to resend.
            return idempotent or method != "POST" or isinstance(exc, httpx.ConnectError)
        assert response is not None
        if response.status_code not in RETRY_STATUS:
            return False
        return idempotent or method != "POST" or response.status_code in (429, 503)

    @staticmethod
    def raise_for(response: httpx.Response) -> None:
        if response.status_code < 400:
            return
        try:
            problem = Problem.model_validate(response.json())
        except (ValueError, TypeError):
            problem = Problem(title=response.reason_phrase or "Error",
                              status=response.status_code, detail=response.text[:500])
        cls = _BY_STATUS.get(response.status_code)
        if cls is None:
            cls = ServerError if response.status_code >= 500 else APIError
        raise cls(response.status_code, problem, response.headers)

    @staticmethod
    def connection_error(exc: Exception) -> APIConnectionError:
        return APIConnectionError(0, Problem(title="Connection failed", status=0,
                                             detail=f"{type(exc).__name__}: {exc}"))

    def wait_step(self, deadline: float | None, poll: float) -> float:
        if deadline is None:
            return poll
        return max(0.0, min(poll, deadline - time.monotonic()))


class _Base:
    def __init__(self, base_url: str = "http://127.0.0.1:8000", *, api_key: str | None = None,
                 timeout: float = 30.0, max_retries: int = 5, backoff: float = 0.25,
                 max_backoff: float = 8.0):
        self._core = _Core(base_url, api_key, timeout, max_retries, backoff, max_backoff)


class Client(_Base):
    """Synchronous SDK.  ``transport`` (e.g. ``httpx.MockTransport``) is injectable."""

    def __init__(self, base_url: str = "http://127.0.0.1:8000", *, transport: Any = None,
                 **kw: Any):
        super().__init__(base_url, **kw)
        c = self._core
        self._http = httpx.Client(base_url=c.base_url, headers=c.headers, transport=transport,
                                  timeout=httpx.Timeout(c.timeout, connect=min(10.0, c.timeout)))

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _request(self, method: str, url: str, *, idempotent: bool = True,
                 **kw: Any) -> httpx.Response:
        c = self._core
        for attempt in range(c.max_retries + 1):
            try:
                request = self._http.build_request(method, url, **kw)
                request.read()  # one buffer: one write, not one per multipart piece
                response = self._http.send(request)
            except httpx.TransportError as exc:
                if attempt >= c.max_retries or not c.retryable(method, idempotent, None, exc):
                    raise c.connection_error(exc) from exc
                time.sleep(c.delay(attempt, None))
                continue
            if attempt < c.max_retries and c.retryable(method, idempotent, response, None):
                time.sleep(c.delay(attempt, response))
                continue
            c.raise_for(response)
            return response
        raise AssertionError("unreachable")

    # ---- health
    def healthz(self) -> dict:
        return self._request("GET", "/healthz").json()

    def ready(self) -> bool:
        try:
            return self._http.get("/readyz").status_code == 200
        except httpx.TransportError:
            return False

    def wait_ready(self, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while not self.ready():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self._core.base_url} not ready after {timeout} s")
            time.sleep(0.2)

    # ---- rigs
    def create_rig(self, rig: dict | str | Path) -> RigOut:
        if isinstance(rig, str | Path):
            rig = json.loads(Path(rig).read_text())
        r = self._request("POST", "/v1/rigs", json=rig, idempotent=False)
        return RigOut.model_validate_json(r.content)

    def get_rig(self, rig_id: str) -> RigOut:
        return RigOut.model_validate_json(self._request("GET", f"/v1/rigs/{rig_id}").content)

    def delete_rig(self, rig_id: str) -> None:
        self._request("DELETE", f"/v1/rigs/{rig_id}")

    # ---- jobs
    def submit(self, **kw: Any) -> Job:
        """Queue a frame: ``rig`` (dict/path) or ``rig_id``; ``silhouettes`` {camera: PNG
        bytes | path | 2-D array}; ``params``; ``kind``; ``volume``/``volume_job_id``."""
        req = self._core.submit_request(**kw)
        r = self._request(req.pop("method"), req.pop("url"), **req)
        return Job.model_validate_json(r.content)

    def submit_capture(self, directory: str | Path, **kw: Any) -> Job:
        rig, pngs = read_capture(directory)
        return self.submit(rig=kw.pop("rig", rig), silhouettes=pngs, **kw)

    def submit_files(self, rig: str | Path | dict, silhouettes: str | Path | list, **kw: Any) -> Job:
        """``silhouettes``: a folder of <camera>.png or a list of PNG paths."""
        paths = (sorted(Path(silhouettes).glob("*.png")) if isinstance(silhouettes, str | Path)
                 else [Path(p) for p in silhouettes])
        return self.submit(rig=rig, silhouettes={p.stem: p.read_bytes() for p in paths}, **kw)

    def get_job(self, job_id: str, wait: float | None = None) -> Job:
        params = {"wait": wait} if wait else None
        timeout = self._core.timeout + (wait or 0)
        r = self._request("GET", f"/v1/jobs/{job_id}", params=params, timeout=timeout)
        return Job.model_validate_json(r.content)

    def wait(self, job_id: str, timeout: float | None = None, poll: float = 30.0,
             raise_on_failure: bool = False) -> Job:
        """Long-poll until the job is done; ``WaitTimeout`` after ``timeout`` seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        job = None
        while True:
            step = self._core.wait_step(deadline, poll)
            job = self.get_job(job_id, wait=step or None)
            if job.status in TERMINAL:
                if raise_on_failure and job.status != "succeeded":
                    raise JobFailed(job)
                return job
            if deadline is not None and time.monotonic() >= deadline:
                raise WaitTimeout(job, timeout or 0)

    def result(self, job_id: str) -> Result:
        return Result.model_validate_json(self._request("GET", f"/v1/jobs/{job_id}/result").content)

    def volume(self, job_id: str) -> bytes:
        return self._request("GET", f"/v1/jobs/{job_id}/volume").content

    def cancel(self, job_id: str) -> Job:
        return Job.model_validate_json(self._request("DELETE", f"/v1/jobs/{job_id}").content)

    def list_jobs(self, status: str | None = None, limit: int = 20,
                  page_token: str | None = None) -> JobList:
        params = {k: v for k, v in {"status": status, "limit": limit,
                                    "page_token": page_token}.items() if v is not None}
        return JobList.model_validate_json(self._request("GET", "/v1/jobs", params=params).content)

    def run(self, timeout: float | None = None, **kw: Any) -> Result:
        """Submit, wait, return the result; ``JobFailed`` if it did not succeed."""
        job = self.wait(self.submit(**kw).id, timeout=timeout, raise_on_failure=True)
        return self.result(job.id)


    # ---- takes (a sequence of frames: consistent left/right, held segment lengths, filter)
    def create_take(self, **kw: Any) -> Take:
        """A new take: ``rig`` (dict/path) or ``rig_id``, ``params`` for every frame, ``fps``,
        ``filter`` (False, or ``{"cutoff_hz", "order"}``), ``hold_segment_lengths``."""
        req = self._core.take_request(**kw)
        r = self._request(req.pop("method"), req.pop("url"), idempotent=False, **req)
        return Take.model_validate_json(r.content)

    def get_take(self, take_id: str) -> Take:
        return Take.model_validate_json(self._request("GET", f"/v1/takes/{take_id}").content)

    def add_frame(self, take_id: str, **kw: Any) -> TakeFrame:
        """One frame of a take: ``silhouettes`` as for :meth:`submit`, ``index`` or
        ``timestamp`` (s); retried safely (an ``Idempotency-Key`` is always sent)."""
        req = self._core.frame_request(take_id, **kw)
        r = self._request(req.pop("method"), req.pop("url"), **req)
        return TakeFrame.model_validate_json(r.content)

    def wait_take(self, take_id: str, timeout: float | None = None, poll: float = 0.5) -> Take:
        """Poll until every frame sent so far has ended; ``WaitTimeout`` after ``timeout`` s."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            take = self.get_take(take_id)
            if take.done:
                return take
            if deadline is not None and time.monotonic() >= deadline:
                raise WaitTimeout(None, timeout or 0, f"take {take_id}")
            time.sleep(self._core.wait_step(deadline, poll))

    def tracks(self, take_id: str, filter: bool = True, consistent: bool = True) -> Tracks:
        params = {"filter": str(filter).lower(), "consistent": str(consistent).lower()}
        r = self._request("GET", f"/v1/takes/{take_id}/tracks", params=params)
        return Tracks.model_validate_json(r.content)

    def export_take(self, take_id: str, format: str = "bvh", filter: bool = True,
                    out_units: str | None = None, y_up: bool = False) -> str:
        """The take's tracks as BVH, TRC, CSV or JSON text."""
        params = self._core.export_params(format, filter, out_units, y_up)
        return self._request("GET", f"/v1/takes/{take_id}/export", params=params).text

    def delete_take(self, take_id: str) -> None:
        self._request("DELETE", f"/v1/takes/{take_id}")



    # ---- Server-Sent Events
    def _events(self, path: str, params: dict, timeout: float | None) -> Any:
        c = self._core
        read = None if timeout is None else timeout + 30.0
        with self._http.stream("GET", path, params=params,
                               timeout=httpx.Timeout(c.timeout, read=read)) as r:
            if r.status_code >= 400:
                r.read()
                c.raise_for(r)
            fields: dict[str, str] = {}
            for line in r.iter_lines():
                if c.sse_line(line, fields):
                    event = c.sse_event(fields)
                    fields = {}
                    if event is not None:
                        yield event

    def job_events(self, job_id: str, timeout: float | None = None) -> Any:
        """Iterate a job's progress events (``{"event", "id", "data"}``) until it ends."""
        params = {} if timeout is None else {"timeout": timeout}
        yield from self._events(f"/v1/jobs/{job_id}/events", params, timeout)

    def take_events(self, take_id: str, until_done: bool = True,
                    timeout: float | None = None) -> Any:
        """Iterate a take's events: ``take`` summaries and each ``frame`` as it ends."""
        params: dict[str, Any] = {"until_done": str(until_done).lower()}
        if timeout is not None:
            params["timeout"] = timeout
        yield from self._events(f"/v1/takes/{take_id}/events", params, timeout)



class AsyncClient(_Base):
    """Asynchronous twin of :class:`Client` (same methods, awaitable)."""

    def __init__(self, base_url: str = "http://127.0.0.1:8000", *, transport: Any = None,
                 **kw: Any):
        super().__init__(base_url, **kw)
        c = self._core
        self._http = httpx.AsyncClient(base_url=c.base_url, headers=c.headers,
                                       transport=transport,
                                       timeout=httpx.Timeout(c.timeout, connect=min(10.0, c.timeout)))

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: Any) -> None:
        await self.close()

    async def close(self) -> None:
        await self._http.aclose()

    async def _request(self, method: str, url: str, *, idempotent: bool = True,
                       **kw: Any) -> httpx.Response:
        c = self._core
        for attempt in range(c.max_retries + 1):
            try:
                request = self._http.build_request(method, url, **kw)
                await request.aread()  # one buffer: one write, not one per multipart piece
                response = await self._http.send(request)
            except httpx.TransportError as exc:
                if attempt >= c.max_retries or not c.retryable(method, idempotent, None, exc):
                    raise c.connection_error(exc) from exc
                await asyncio.sleep(c.delay(attempt, None))
                continue
            if attempt < c.max_retries and c.retryable(method, idempotent, response, None):
                await asyncio.sleep(c.delay(attempt, response))
                continue
            c.raise_for(response)
            return response
        raise AssertionError("unreachable")

    async def healthz(self) -> dict:
        return (await self._request("GET", "/healthz")).json()

    async def ready(self) -> bool:
        try:
            return (await self._http.get("/readyz")).status_code == 200
        except httpx.TransportError:
            return False

    async def wait_ready(self, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while not await self.ready():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self._core.base_url} not ready after {timeout} s")
            await asyncio.sleep(0.2)

    async def create_rig(self, rig: dict | str | Path) -> RigOut:
        if isinstance(rig, str | Path):
            rig = json.loads(Path(rig).read_text())
        r = await self._request("POST", "/v1/rigs", json=rig, idempotent=False)
        return RigOut.model_validate_json(r.content)

    async def get_rig(self, rig_id: str) -> RigOut:
        r = await self._request("GET", f"/v1/rigs/{rig_id}")
        return RigOut.model_validate_json(r.content)

    async def delete_rig(self, rig_id: str) -> None:
        await self._request("DELETE", f"/v1/rigs/{rig_id}")

    async def submit(self, **kw: Any) -> Job:
        req = self._core.submit_request(**kw)
        r = await self._request(req.pop("method"), req.pop("url"), **req)
        return Job.model_validate_json(r.content)

    async def submit_capture(self, directory: str | Path, **kw: Any) -> Job:
        rig, pngs = read_capture(directory)
        return await self.submit(rig=kw.pop("rig", rig), silhouettes=pngs, **kw)

    async def get_job(self, job_id: str, wait: float | None = None) -> Job:
        params = {"wait": wait} if wait else None
        r = await self._request("GET", f"/v1/jobs/{job_id}", params=params,
                                timeout=self._core.timeout + (wait or 0))
        return Job.model_validate_json(r.content)

    async def wait(self, job_id: str, timeout: float | None = None, poll: float = 30.0,
                   raise_on_failure: bool = False) -> Job:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            step = self._core.wait_step(deadline, poll)
            job = await self.get_job(job_id, wait=step or None)
            if job.status in TERMINAL:
                if raise_on_failure and job.status != "succeeded":
                    raise JobFailed(job)
                return job
            if deadline is not None and time.monotonic() >= deadline:
                raise WaitTimeout(job, timeout or 0)

    async def result(self, job_id: str) -> Result:
        r = await self._request("GET", f"/v1/jobs/{job_id}/result")
        return Result.model_validate_json(r.content)

    async def volume(self, job_id: str) -> bytes:
        return (await self._request("GET", f"/v1/jobs/{job_id}/volume")).content

    async def cancel(self, job_id: str) -> Job:
        r = await self._request("DELETE", f"/v1/jobs/{job_id}")
        return Job.model_validate_json(r.content)

    async def list_jobs(self, status: str | None = None, limit: int = 20,
                        page_token: str | None = None) -> JobList:
        params = {k: v for k, v in {"status": status, "limit": limit,
                                    "page_token": page_token}.items() if v is not None}
        r = await self._request("GET", "/v1/jobs", params=params)
        return JobList.model_validate_json(r.content)

    async def run(self, timeout: float | None = None, **kw: Any) -> Result:
        job = await self.wait((await self.submit(**kw)).id, timeout=timeout, raise_on_failure=True)
        return await self.result(job.id)


    async def create_take(self, **kw: Any) -> Take:
        req = self._core.take_request(**kw)
        r = await self._request(req.pop("method"), req.pop("url"), idempotent=False, **req)
        return Take.model_validate_json(r.content)

    async def get_take(self, take_id: str) -> Take:
        r = await self._request("GET", f"/v1/takes/{take_id}")
        return Take.model_validate_json(r.content)

    async def add_frame(self, take_id: str, **kw: Any) -> TakeFrame:
        req = self._core.frame_request(take_id, **kw)
        r = await self._request(req.pop("method"), req.pop("url"), **req)
        return TakeFrame.model_validate_json(r.content)

    async def wait_take(self, take_id: str, timeout: float | None = None,
                        poll: float = 0.5) -> Take:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            take = await self.get_take(take_id)
            if take.done:
                return take
            if deadline is not None and time.monotonic() >= deadline:
                raise WaitTimeout(None, timeout or 0, f"take {take_id}")
            await asyncio.sleep(self._core.wait_step(deadline, poll))

    async def tracks(self, take_id: str, filter: bool = True, consistent: bool = True) -> Tracks:
        params = {"filter": str(filter).lower(), "consistent": str(consistent).lower()}
        r = await self._request("GET", f"/v1/takes/{take_id}/tracks", params=params)
        return Tracks.model_validate_json(r.content)

    async def export_take(self, take_id: str, format: str = "bvh", filter: bool = True,
                          out_units: str | None = None, y_up: bool = False) -> str:
        params = self._core.export_params(format, filter, out_units, y_up)
        return (await self._request("GET", f"/v1/takes/{take_id}/export", params=params)).text

    async def delete_take(self, take_id: str) -> None:
        await self._request("DELETE", f"/v1/takes/{take_id}")


    async def _events(self, path: str, params: dict, timeout: float | None) -> Any:
        c = self._core
        read = None if timeout is None else timeout + 30.0
        async with self._http.stream("GET", path, params=params,
                                     timeout=httpx.Timeout(c.timeout, read=read)) as r:
            if r.status_code >= 400:
                await r.aread()
                c.raise_for(r)
            fields: dict[str, str] = {}
            async for line in r.aiter_lines():
                if c.sse_line(line, fields):
                    event = c.sse_event(fields)
                    fields = {}
                    if event is not None:
                        yield event

    async def job_events(self, job_id: str, timeout: float | None = None) -> Any:
        params = {} if timeout is None else {"timeout": timeout}
        async for event in self._events(f"/v1/jobs/{job_id}/events", params, timeout):
            yield event

    async def take_events(self, take_id: str, until_done: bool = True,
                          timeout: float | None = None) -> Any:
        params: dict[str, Any] = {"until_done": str(until_done).lower()}
        if timeout is not None:
            params["timeout"] = timeout
        async for event in self._events(f"/v1/takes/{take_id}/events", params, timeout):
            yield event
