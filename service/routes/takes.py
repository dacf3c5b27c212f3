"""Takes: frame sequences of one rig; tracks (left/right consistent, filtered) and exports."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any, Literal

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.responses import StreamingResponse
from hullskel.service import takes as T
from hullskel.service.jobs import dumps
from hullskel.service.models import TERMINAL, Problem
from hullskel.service.problems import ProblemError
from hullskel.service.routes.common import (
    PROBLEMS,
    authorize,
    is_json,
    manager_of,
    sse,
    store_of,
)
from hullskel.service.routes.jobs import (
    MAX_PARTS,
    MAX_TEXT_PART,
    _parse_json,
    _parse_multipart,
    job_view,
)
from starlette.concurrency import run_in_threadpool

router = APIRouter(
    prefix="/v1/takes", tags=["takes"], dependencies=[Depends(authorize)], responses=PROBLEMS
)

_TAKE_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "rig_id": {"type": "string"},
                        "rig": {"$ref": "#/components/schemas/Rig"},
                        "params": {"$ref": "#/components/schemas/Params"},
                        "fps": {"type": "number", "default": T.DEFAULT_FPS},
                        "filter": {
                            "description": "true/omitted: Butterworth 6 Hz order 4; false: none; or "
                            "{type: butterworth, cutoff_hz, order}",
                            "oneOf": [{"type": "boolean"}, {"type": "object"}],
                        },
                        "hold_segment_lengths": {
                            "type": "integer",
                            "default": T.DEFAULT_HOLD,
                            "description": "good frames after which segment lengths are "
                            "held (0: never)",
                        },
                    },
                }
            }
        },
    }
}
_FRAME_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "index": {"type": "integer"},
                        "timestamp": {"type": "number", "description": "seconds"},
                        "silhouette": {
                            "type": "array",
                            "items": {"type": "string", "format": "binary"},
                        },
                        "params": {
                            "type": "string",
                            "description": "params JSON (overrides the take's)",
                        },
                    },
                }
            },
            "application/json": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "index": {"type": "integer"},
                        "timestamp": {"type": "number"},
                        "silhouettes": {
                            "type": "object",
                            "additionalProperties": {"type": "string"},
                        },
                        "params": {"type": "object"},
                    },
                }
            },
        },
    }
}


def takes_of(request: Request) -> T.TakeStore:
    return request.app.state.takes  # made in the app's lifespan (service/app.py)


def tenant_of(request: Request) -> str | None:
    """The caller's tenant, as ``authorize`` (this router's dependency) left it; None: auth off."""
    return getattr(request.state, "tenant", None)


def _json(body: Any, status: int = 200, headers: dict | None = None) -> Response:
    return Response(dumps(body), status_code=status, media_type="application/json", headers=headers)


def _take(request: Request, take_id: str) -> dict:
    take = takes_of(request).get(take_id, tenant_of(request))
    if take is None:
        raise ProblemError(404, "Not found", f"no take {take_id}", slug="not-found")
    return take


def _state(request: Request, take_id: str) -> tuple[dict, list[dict]]:
    take = _take(request, take_id)
    takes, store = takes_of(request), store_of(request)
    frames = T.frame_states(takes, store, take)
    take = T.refresh_lengths(takes, take, frames)
    return take, frames


@router.post(
    "",
    status_code=201,
    openapi_extra=_TAKE_BODY,
    responses={422: {"model": Problem, "description": "invalid take"}},
)
async def create_take(request: Request):
    """A new take: its rig, the params of every frame, fps, filter, segment-length policy."""
    if not is_json(request):
        raise ProblemError(
            415, "Unsupported media type", "send application/json", slug="unsupported-media-type"
        )
    try:
        body = json.loads(await request.body())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProblemError(400, "Malformed JSON", str(exc), slug="malformed") from None
    cols = await run_in_threadpool(T.validate_take, body, store_of(request), tenant_of(request))
    take = await run_in_threadpool(
        lambda: takes_of(request).create(tenant=tenant_of(request), **cols)
    )
    return _json(T.take_view(take, []), 201, {"Location": f"/v1/takes/{take['id']}"})


@router.get("/{take_id}")
async def get_take(request: Request, take_id: str):
    """The take with each frame's job status, and whether segment lengths are held yet."""
    take, frames = await run_in_threadpool(_state, request, take_id)
    return _json(T.take_view(take, frames))


@router.delete("/{take_id}", status_code=204, response_class=Response)
async def delete_take(request: Request, take_id: str):
    """Forget the take (its jobs and their results stay)."""
    if not await run_in_threadpool(takes_of(request).delete, take_id, tenant_of(request)):
        raise ProblemError(404, "Not found", f"no take {take_id}", slug="not-found")
    return Response(status_code=204)


@router.post(
    "/{take_id}/frames",
    status_code=202,
    openapi_extra=_FRAME_BODY,
    responses={
        409: {"model": Problem, "description": "a frame with this index exists"},
        422: {"model": Problem, "description": "invalid input"},
        429: {"model": Problem, "description": "queue full (Retry-After)"},
    },
)
async def add_frame(
    request: Request,
    take_id: str,
    idempotency_key: str | None = Header(None, alias="Idempotency-Key", max_length=255),
):
    """One frame (silhouettes as for ``POST /v1/jobs``, plus ``index`` or ``timestamp``)."""
    take = await run_in_threadpool(_take, request, take_id)
    if take["segment_lengths"] is None and take["hold_after"] > 0:  # maybe they can be held now
        take, _ = await run_in_threadpool(_state, request, take_id)
    mt = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if mt == "multipart/form-data":
        form = await request.form(
            max_files=MAX_PARTS, max_fields=MAX_PARTS, max_part_size=MAX_TEXT_PART
        )  # cached: the parser reuses it
        index, timestamp = form.get("index"), form.get("timestamp")
        sub = await _parse_multipart(request)
        sub.errors = [e for e in sub.errors if e["loc"] not in (["index"], ["timestamp"])]
    elif is_json(request):
        raw = await request.body()
        sub = _parse_json(raw)
        body = json.loads(raw)
        index, timestamp = body.get("index"), body.get("timestamp")
    else:
        raise ProblemError(
            415,
            "Unsupported media type",
            "send multipart/form-data or application/json",
            slug="unsupported-media-type",
        )
    if sub.rig is not None or sub.rig_id is not None:
        sub.errors.append({"loc": ["rig"], "msg": "a take's frames use the take's rig"})
    takes = takes_of(request)
    slot, index, timestamp = T.frame_slot(take, index, timestamp, takes.next_slot(take_id))
    sub.rig = take["rig"]
    sub.params, held = T.frame_job_params(takes, store_of(request), take, slot, sub.params)
    sub.idempotency_key = idempotency_key
    if takes.has_slot(take_id, slot) and idempotency_key is None:
        raise ProblemError(
            409, "Frame exists", f"take {take_id} has a frame at slot {slot}", slug="frame-exists"
        )
    manager = manager_of(request)
    job, replayed = await run_in_threadpool(manager.submit, sub, tenant_of(request))
    if not (replayed and takes.frame_by_job(take_id, job["id"])):
        try:
            takes.add_frame(take_id, slot, index, timestamp, job["id"], held)
        except T.FrameExists:
            if not replayed:
                await run_in_threadpool(manager.cancel, job["id"], tenant_of(request))
            raise ProblemError(
                409,
                "Frame exists",
                f"take {take_id} has a frame at slot {slot}",
                slug="frame-exists",
            ) from None
    view = {
        **job_view(job, store_of(request)),
        "take_id": take_id,
        "slot": slot,
        "index": index,
        "timestamp": timestamp,
        "segment_lengths_held": held,
    }
    return _json(
        view, 202, {"Location": f"/v1/jobs/{job['id']}", "Retry-After": str(manager.retry_after())}
    )


@router.get("/{take_id}/tracks")
async def get_tracks(
    request: Request,
    take_id: str,
    filter: bool = Query(True, description="apply the take's filter"),
    consistent: bool = Query(True, description="left/right consistency"),
):
    """Joints per frame slot (first..last), after left/right consistency and the filter."""
    take, frames = await run_in_threadpool(_state, request, take_id)
    return _json(await run_in_threadpool(T.tracks_view, take, frames, consistent, filter))


@router.get(
    "/{take_id}/export",
    responses={
        200: {
            "content": {m: {} for m in set(T.EXPORT_MEDIA.values())},
            "description": "BVH, TRC, CSV or JSON joint tracks",
        },
        409: {"model": Problem, "description": "no frame has succeeded yet"},
    },
)
async def export_take(
    request: Request,
    take_id: str,
    format: Literal["bvh", "trc", "csv", "json"] = Query("bvh"),
    filter: bool = Query(True, description="apply the take's filter"),
    out_units: str | None = Query(
        None, description="mm, cm, dm or m (BVH/TRC default m, CSV/JSON the rig's)"
    ),
    y_up: bool = Query(False, description="TRC: OpenSim Y-up axes"),
):
    """The take's tracks as a file (``hullskel.worker.io.export``); missing frames as the format allows."""
    take, frames = await run_in_threadpool(_state, request, take_id)
    text = await run_in_threadpool(
        lambda: T.export_text(take, frames, format, filtered=filter, out_units=out_units, y_up=y_up)
    )
    return Response(
        text,
        media_type=T.EXPORT_MEDIA[format],
        headers={"Content-Disposition": f'attachment; filename="{take_id}.{format}"'},
    )


EVENTS_POLL_S = 0.5  # a take's state is rebuilt from its frames: as often as GET would be polled
EVENTS_HEARTBEAT_S = 15.0


@router.get(
    "/{take_id}/events",
    responses={
        200: {
            "content": {"text/event-stream": {}},
            "description": "`event: take` (frame_count, counts, done, "
            "segment_lengths) on each change, and `event: frame` "
            "(slot, job_id, status) as each frame ends",
        }
    },
)
async def take_events(
    request: Request,
    take_id: str,
    timeout: float = Query(
        3600.0, gt=0, le=86400, description="close the stream after this many seconds"
    ),
    until_done: bool = Query(False, description="close it once every frame sent so far has ended"),
):
    """Server-Sent Events of a take: its summary as it changes and each frame as it ends."""
    take, frames = await run_in_threadpool(_state, request, take_id)  # 404 before streaming

    async def stream():
        nonlocal take, frames
        seq, last, ended, beat = 0, None, set(), time.monotonic()
        deadline = time.monotonic() + timeout
        yield "retry: 1000\n\n"
        while True:
            for fr in frames:
                if fr["status"] in TERMINAL and fr["slot"] not in ended:
                    ended.add(fr["slot"])
                    seq += 1
                    yield sse(
                        "frame",
                        {"slot": fr["slot"], "job_id": fr["job_id"], "status": fr["status"]},
                        seq,
                    )
            summary = T.take_summary(take, frames)
            if summary != last:
                last, seq, beat = summary, seq + 1, time.monotonic()
                yield sse("take", summary, seq)
            if (
                (until_done and summary["done"] and summary["frame_count"])
                or time.monotonic() > deadline
                or await request.is_disconnected()
            ):
                return
            if time.monotonic() - beat > EVENTS_HEARTBEAT_S:
                beat = time.monotonic()
                yield ": keep-alive\n\n"
            await asyncio.sleep(EVENTS_POLL_S)
            try:
                take, frames = await run_in_threadpool(_state, request, take_id)
            except ProblemError:  # deleted meanwhile
                return

    return StreamingResponse(
        stream(),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
