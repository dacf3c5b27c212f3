"""App factory: settings, store, executor, routers, middleware and problem+json errors."""

from __future__ import annotations

import asyncio
import functools
import json
import logging
import sys
import time
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from hullskel.service import models
from hullskel.service.auth import FailureLimiter, KeyRing
from hullskel.service.jobs import JobManager
from hullskel.service.problems import PROBLEM_BASE, ProblemError
from hullskel.service.settings import Settings
from hullskel.service.store import StorageError, Store, StoreBusy
from pydantic.json_schema import models_json_schema
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger("hullskel.http")
PROBLEM_JSON = "application/problem+json"
_HTTP_TITLES = {
    400: "Bad request",
    401: "Unauthorized",
    403: "Forbidden",
    404: "Not found",
    405: "Method not allowed",
    409: "Conflict",
    413: "Request too large",
    415: "Unsupported media type",
    422: "Invalid input",
    429: "Too many requests",
    500: "Internal error",
    503: "Unavailable",
}


class BodyTooLarge(Exception):
    pass


def problem_response(
    status: int,
    title: str,
    detail: str = "",
    *,
    slug: str | None = None,
    errors: list | None = None,
    headers: dict | None = None,
    **extra: Any,
) -> JSONResponse:
    body = ProblemError(status, title, detail, slug=slug, errors=errors, **extra).body()
    return JSONResponse(body, status_code=status, media_type=PROBLEM_JSON, headers=headers)


class BodyLimit:
    """413 for bodies above ``limit`` bytes: at once from Content-Length, else while streaming."""

    def __init__(self, app: Any, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    too_big = int(value) > self.limit
                except ValueError:
                    too_big = False
                if too_big:
                    resp = problem_response(
                        413,
                        "Request too large",
                        f"the body is larger than {self.limit} bytes",
                        slug="too-large",
                    )
                    return await resp(scope, receive, send)
        seen = 0

        async def limited() -> dict:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise BodyTooLarge()
            return message

        await self.app(scope, limited, send)


class AccessLog:
    """One log line per request (method, path, status, ms); plain ASGI, no task groups."""

    def __init__(self, app: Any):
        self.app = app

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        t0, status = time.perf_counter(), [500]

        async def sending(message: dict) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, sending)
        finally:
            extra = {"ms": round((time.perf_counter() - t0) * 1e3, 2)}
            tenant = (scope.get("state") or {}).get("tenant")
            if tenant:
                extra["tenant"] = tenant  # a digest prefix; the key itself is never logged
            log.info("%s %s %d", scope["method"], scope["path"][:200], status[0], extra=extra)


class JsonFormatter(logging.Formatter):
    """One JSON object a line: time, level, logger, message and any job_id/worker/etc."""

    _skip = set(logging.LogRecord("", 0, "", 0, "", (), None).__dict__) | {"message", "asctime"}

    def format(self, record: logging.LogRecord) -> str:
        out = {
            "ts": self.formatTime(record, "%Y-%m-%dT%H:%M:%S") + f".{int(record.msecs):03d}",
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        out.update({k: v for k, v in record.__dict__.items() if k not in self._skip})
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


def configure_logging(settings: Settings) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        JsonFormatter()
        if settings.log_json
        else logging.Formatter("%(asctime)s %(levelname)s %(name)s %(message)s")
    )
    root = logging.getLogger("hullskel")
    root.handlers[:] = [handler]
    root.setLevel(settings.log_level.upper())
    root.propagate = False


def _custom_openapi(app: FastAPI) -> dict:
    if app.openapi_schema:
        return app.openapi_schema
    spec = get_openapi(
        title=app.title, version=app.version, description=app.description, routes=app.routes
    )
    _, defs = models_json_schema(
        [(m, "validation") for m in (models.JobSubmit, models.Rig, models.Problem)],
        ref_template="#/components/schemas/{model}",
    )
    schemas = spec.setdefault("components", {}).setdefault("schemas", {})
    for name, schema in defs.get("$defs", {}).items():
        schemas.setdefault(name, schema)
    app.openapi_schema = spec
    return spec


LOOPBACK = ("127.0.0.1", "::1", "localhost")


def log_access_mode(settings: Settings, keys: KeyRing) -> None:
    """Say at start who may come in: keyed tenants, or anyone who can reach the port."""
    if keys.enabled:
        log.info(
            "API keys on: %d tenant(s) %s; /v1/* needs 'Authorization: Bearer <key>'%s",
            len(keys.digests),
            keys.tenants,
            "; /metrics too" if settings.metrics_auth else "; /metrics is open",
        )
    elif settings.host in LOOPBACK or settings.host.startswith("127."):
        log.warning(
            "no API keys configured (HULLSKEL_API_KEYS): open access, listening on "
            "loopback %s only",
            settings.host,
        )
    else:
        log.warning(
            "no API keys configured (HULLSKEL_API_KEYS) and listening on %s: anyone "
            "who reaches this port can submit and read every job; set "
            "HULLSKEL_API_KEYS or bind 127.0.0.1",
            settings.host,
        )


def create_app(settings: Settings | None = None, executor: Any = None) -> FastAPI:
    """The service.  ``executor`` replaces the one ``settings`` would build (tests, Dask)."""
    from hullskel.service.routes import health, job_views, jobs, rigs, takes, viewer
    from hullskel.service.takes import TakeStore, dispatch_params
    from hullskel.worker.executors import make_executor

    settings = settings or Settings()
    keys = KeyRing.from_settings(settings)  # raises on an unreadable or empty key file
    store = Store(settings.data_dir, settings.sqlite_busy_timeout_s, settings.sqlite_retry_s)
    if executor is None:
        executor = make_executor(
            settings.executor,
            settings.workers,
            settings.data_dir,
            settings.job_fn,
            settings.warm_up,
            settings.dask_address,
        )
    manager = JobManager(settings, store, executor)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        log_access_mode(settings, keys)
        app.state.takes = TakeStore(store)  # the take tables, on the store's connection
        manager.dispatch_params = functools.partial(dispatch_params, app.state.takes, store)
        manager.start(asyncio.get_running_loop())
        try:
            yield
        finally:
            await asyncio.get_running_loop().run_in_executor(None, manager.stop)
            store.close()

    app = FastAPI(
        title="hullskel",
        version="1.0.0",
        lifespan=lifespan,
        description="Rigid human skeleton (15 joints) from multi-view silhouettes. "
        "Errors are RFC 9457 problem+json.",
    )
    app.state.settings, app.state.store, app.state.manager = settings, store, manager
    app.state.keys = keys
    app.state.auth_limiter = FailureLimiter(settings.auth_fail_limit, settings.auth_fail_window_s)
    app.include_router(rigs.router)
    app.include_router(jobs.router)
    app.include_router(job_views.router)
    app.include_router(takes.router)
    app.include_router(viewer.router)
    app.include_router(health.router)
    app.openapi = lambda: _custom_openapi(app)  # type: ignore[method-assign]

    app.add_middleware(AccessLog)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)

    @app.exception_handler(ProblemError)
    async def _problem(request: Request, exc: ProblemError):
        return JSONResponse(
            exc.body(), status_code=exc.status, media_type=PROBLEM_JSON, headers=exc.headers
        )

    @app.exception_handler(StorageError)
    async def _storage(request: Request, exc: StorageError):
        return problem_response(
            503,
            "Storage unavailable",
            f"the job could not be stored: {exc.reason}",
            slug="storage-unavailable",
            headers={"Retry-After": "30"},
        )

    @app.exception_handler(StoreBusy)
    async def _busy(request: Request, exc: StoreBusy):
        return problem_response(
            503, "Database busy", str(exc), slug="busy", headers={"Retry-After": "5"}
        )

    @app.exception_handler(BodyTooLarge)
    async def _too_large(request: Request, exc: BodyTooLarge):
        return problem_response(
            413,
            "Request too large",
            f"the body is larger than {settings.max_body_bytes} bytes",
            slug="too-large",
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        title = _HTTP_TITLES.get(exc.status_code, "Error")
        detail = exc.detail if isinstance(exc.detail, str) else json.dumps(exc.detail)
        return problem_response(
            exc.status_code, title, detail, headers=getattr(exc, "headers", None)
        )

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        errors = [{"loc": list(e.get("loc", [])), "msg": e.get("msg", "")} for e in exc.errors()]
        return problem_response(
            422,
            "Invalid input",
            "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors),
            slug="invalid-input",
            errors=errors,
        )

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception):
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem_response(500, "Internal error", f"{type(exc).__name__}", slug="internal")

    return app


__all__ = ["create_app", "configure_logging", "PROBLEM_BASE", "problem_response"]
