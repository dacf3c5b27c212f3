"""Rigs: register a calibrated camera set once, submit frames against its id."""

from __future__ import annotations

import json

from fastapi import APIRouter, Depends, Request, Response
from starlette.concurrency import run_in_threadpool

from service.jobs import ProblemError, invalid
from service.models import Problem, RigOut
from service.routes.common import PROBLEMS, authorize, is_json, store_of

router = APIRouter(prefix="/v1/rigs", tags=["rigs"], dependencies=[Depends(authorize)],
                   responses=PROBLEMS)


async def read_json(request: Request) -> object:
    if not is_json(request):
        raise ProblemError(415, "Unsupported media type", "send application/json",
                           slug="unsupported-media-type")
    raw = await request.body()
    try:
        return json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProblemError(400, "Malformed JSON", str(exc), slug="malformed") from None


@router.post(
    "", status_code=201, response_model=RigOut,
    openapi_extra={"requestBody": {"required": True, "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/Rig"}}}}},
    responses={422: {"model": Problem, "description": "invalid rig"}})
async def create_rig(request: Request, response: Response):
    """Register a rig; it is validated exactly as a job's rig would be."""
    from worker.camera import RigError, parse_rig

    body = await read_json(request)
    try:
        parse_rig(body)
    except RigError as exc:
        raise invalid(exc.errors) from None
    rig = await run_in_threadpool(store_of(request).put_rig, body)
    response.headers["Location"] = f"/v1/rigs/{rig['id']}"
    return rig


@router.get("/{rig_id}", response_model=RigOut)
async def get_rig(rig_id: str, request: Request):
    rig = store_of(request).get_rig(rig_id)
    if rig is None:
        raise ProblemError(404, "Not found", f"no rig {rig_id}", slug="not-found")
    return rig


@router.delete("/{rig_id}", status_code=204, response_class=Response)
async def delete_rig(rig_id: str, request: Request):
    if not store_of(request).delete_rig(rig_id):
        raise ProblemError(404, "Not found", f"no rig {rig_id}", slug="not-found")
    return Response(status_code=204)
