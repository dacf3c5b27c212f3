"""What every router shares: dependencies (store, manager, auth) and documented problems."""

from __future__ import annotations

import hmac

from fastapi import Request

from service.jobs import JobManager, ProblemError
from service.models import Problem
from service.store import Store

PROBLEMS = {
    400: {"model": Problem, "description": "malformed request"},
    401: {"model": Problem, "description": "missing credentials (when an API key is set)"},
    403: {"model": Problem, "description": "wrong credentials"},
    404: {"model": Problem, "description": "unknown id"},
    413: {"model": Problem, "description": "body too large"},
    415: {"model": Problem, "description": "unsupported media type"},
}


def store_of(request: Request) -> Store:
    return request.app.state.store


def manager_of(request: Request) -> JobManager:
    return request.app.state.manager


def is_json(request: Request) -> bool:
    mt = request.headers.get("content-type", "").split(";")[0].strip().lower()
    return mt == "application/json" or (mt.startswith("application/") and mt.endswith("+json"))


def authorize(request: Request) -> None:
    """With ``HULLSKEL_API_KEY`` set: ``Authorization: Bearer KEY`` or ``X-API-Key: KEY``."""
    key = request.app.state.settings.api_key
    if not key:
        return
    given = request.headers.get("x-api-key")
    auth = request.headers.get("authorization", "")
    if given is None and auth.lower().startswith("bearer "):
        given = auth[7:].strip()
    if not given:
        raise ProblemError(401, "Unauthorized", "an API key is required", slug="unauthorized",
                           headers={"WWW-Authenticate": "Bearer"})
    if not hmac.compare_digest(given.encode(), key.encode()):
        raise ProblemError(403, "Forbidden", "wrong API key", slug="forbidden")
