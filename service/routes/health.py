"""Liveness, readiness (every worker warmed up) and Prometheus metrics."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.jobs import ProblemError
from service.models import Health, Problem
from service.routes.common import manager_of

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, response_model_exclude_none=True)
async def healthz():
    """The process answers."""
    return {"status": "ok"}


@router.get("/readyz", response_model=Health,
            responses={503: {"model": Problem, "description": "workers not warmed up yet"}})
async def readyz(request: Request):
    """200 once every worker is warmed up (Numba compiled) and jobs can run."""
    manager = manager_of(request)
    if not manager.ready:
        detail = manager.start_error or "workers are warming up"
        raise ProblemError(503, "Not ready", detail, slug="not-ready",
                           headers={"Retry-After": "2"})
    return {"status": "ready", "workers": manager.executor.capacity,
            "executor": getattr(manager.executor, "kind", type(manager.executor).__name__),
            "queue_depth": manager.queue_depth()}


@router.get("/metrics", response_class=Response,
            responses={200: {"content": {CONTENT_TYPE_LATEST: {}}}})
async def metrics(request: Request):
    """Prometheus text: jobs by status, stage durations, queue depth, worker restarts."""
    return Response(generate_latest(manager_of(request).metrics.registry),
                    media_type=CONTENT_TYPE_LATEST)
