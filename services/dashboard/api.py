"""The JSON API under /api/ (documented by FastAPI's OpenAPI at /docs), /healthz and /metrics."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request, Response
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from fgc_common import control, registry

from .access import Caller, api_reader, end_session, login_client, operator, set_session_cookie
from .captures import CaptureFilters, Paging, api_filters, api_paging
from .controls import ControlUnavailable, RequestError
from .images import FORMATS, DecodeBusy, contained
from .store import StoreUnavailable

router = APIRouter()

CaptureId = Annotated[str, Path(pattern=registry.CAPTURE_ID_PATTERN, description="a capture id (UUIDv7 or similar)")]
Label = Annotated[str, Path(pattern=registry.LABEL_PATTERN, description="a camera label")]
Responses = dict[int | str, dict[str, Any]]  # FastAPI's `responses=` (OpenAPI documentation)

NOT_FOUND: Responses = {404: {"description": "no such capture, camera or file"}}
NEEDS_LOGIN: Responses = {401: {"description": "login required"}}
STORE_DOWN: Responses = {503: {"description": "the recorder's database cannot be read"}}


def _store_down(exc: StoreUnavailable) -> HTTPException:
    return HTTPException(503, f"event store unavailable: {exc}")


# ---- live state -------------------------------------------------------------------------------------
@router.get("/api/state", tags=["live"], responses=NEEDS_LOGIN)
def state(request: Request, _: Caller = Depends(api_reader)) -> dict[str, Any]:
    """The whole read model: services, motor, scheduler, cameras, captures, errors, gaps, disk, history."""
    return request.app.state.dash.snapshot()


@router.get("/api/coverage", tags=["live"], responses=NEEDS_LOGIN)
def coverage(request: Request, _: Caller = Depends(api_reader)) -> dict[str, Any]:
    """The scan grid as rows of pitch × columns of yaw, each cell the latest image of each camera there;
    in control code 1 the headings pointed at."""
    return request.app.state.dash.coverage()


@router.get("/api/tail", tags=["live"], responses=NEEDS_LOGIN)
def tail(
    request: Request,
    after: Annotated[int, Query(ge=0, description="only entries after this serial number")] = 0,
    type: Annotated[str | None, Query(max_length=64, description="event type or its prefix")] = None,
    topic: Annotated[str | None, Query(max_length=256, description="MQTT filter (+, #) or substring")] = None,
    source: Annotated[str | None, Query(max_length=128, description="substring of the envelope source")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    _: Caller = Depends(api_reader),
) -> dict[str, Any]:
    """The newest bus events the dashboard saw (it keeps the last 2000), oldest first."""
    dash = request.app.state.dash
    with dash.lock:
        entries = dash.state.tail.query(after=after, type_=type, topic=topic, source=source, limit=limit)
        last = dash.state.tail.last_seq
    return {"last_seq": last, "entries": [e.view() for e in entries]}


# ---- the catalog ------------------------------------------------------------------------------------
def _capture_json(cap) -> dict[str, Any]:
    d = cap.to_dict()
    base = f"/api/captures/{cap.capture_id}"
    for f in d["files"]:
        f["urls"] = {
            "thumbnail": f"{base}/{f['label']}/thumbnail" if f.get("thumbnail_path") else None,
            "png": f"{base}/{f['label']}/image?format=png",
            "jpeg": f"{base}/{f['label']}/image?format=jpeg",
            "jxl": f"{base}/{f['label']}/jxl",
            "metadata": f"{base}/{f['label']}/metadata",
        }
    d["trace_url"] = f"/api/trace/{cap.capture_id}"
    return d


@router.get("/api/captures", tags=["captures"], responses={**NEEDS_LOGIN, **STORE_DOWN, 422: {}})
def captures(
    request: Request,
    f: CaptureFilters = Depends(api_filters),
    paging: Paging = Depends(api_paging),
    _: Caller = Depends(api_reader),
) -> dict[str, Any]:
    """One page of the recorder's capture catalog, newest first."""
    try:
        page = request.app.state.dash.store.page(f, paging.offset, paging.limit)
    except StoreUnavailable as exc:
        raise _store_down(exc) from None
    return {
        "total": page.total,
        "offset": paging.offset,
        "limit": paging.limit,
        **paging.links(page.total),
        "items": [_capture_json(c) for c in page.captures],
    }


@router.get("/api/captures/{capture_id}", tags=["captures"], responses={**NOT_FOUND, **NEEDS_LOGIN, **STORE_DOWN})
def capture(request: Request, capture_id: CaptureId, _: Caller = Depends(api_reader)) -> dict[str, Any]:
    """One capture: trigger position and time, each camera's frame and stored file."""
    try:
        cap = request.app.state.dash.store.capture(capture_id)
    except StoreUnavailable as exc:
        raise _store_down(exc) from None
    if cap is None:
        raise HTTPException(404, f"no capture {capture_id!r} in the catalog")
    return _capture_json(cap)


def _file(request: Request, capture_id: str, label: str, key: str, suffix: str):
    dash = request.app.state.dash
    data = dash.stored_file(capture_id, label)
    if data is None or not data.get(key):
        raise HTTPException(404, f"no stored image of camera {label!r} for capture {capture_id!r}")
    path = contained(dash.paths.output_dir, data[key], suffix)
    if path is None:  # missing, or a path (or symlink) that leads outside the output directory
        raise HTTPException(404, f"the file of {capture_id}/{label} is not in the output directory")
    return data, path


IMAGE: Responses = {200: {"content": {"image/jpeg": {}, "image/png": {}}}}


@router.get(
    "/api/captures/{capture_id}/{label}/thumbnail",
    tags=["images"],
    response_class=Response,
    responses={**IMAGE, **NOT_FOUND, **NEEDS_LOGIN},
)
def thumbnail(request: Request, capture_id: CaptureId, label: Label, _: Caller = Depends(api_reader)):
    """The encoder-worker's JPEG thumbnail."""
    _, path = _file(request, capture_id, label, "thumbnail_path", ".thumb.jpg")
    return Response(path.read_bytes(), media_type="image/jpeg", headers={"Cache-Control": "max-age=3600"})


@router.get(
    "/api/captures/{capture_id}/{label}/image",
    tags=["images"],
    response_class=Response,
    responses={**IMAGE, **NOT_FOUND, **NEEDS_LOGIN, 422: {"description": "cannot be decoded"}, 503: {}},
)
def image(
    request: Request,
    capture_id: CaptureId,
    label: Label,
    format: Annotated[Literal["png", "jpeg"], Query(description="the browser cannot show JPEG XL")] = "jpeg",
    _: Caller = Depends(api_reader),
):
    """The full image, decoded on the server from its .jxl (cached, least recently used out)."""
    data, path = _file(request, capture_id, label, "path", ".jxl")
    try:
        size = (data.get("width"), data.get("height"))
        body = request.app.state.dash.cache.get(path, data.get("pixel_format"), format, size)
    except DecodeBusy as exc:
        raise HTTPException(503, f"busy decoding other images: {exc}", headers={"Retry-After": "5"}) from None
    except (OSError, ValueError, RuntimeError) as exc:
        raise HTTPException(422, f"cannot decode {path.name}: {exc}") from None
    return Response(body, media_type=FORMATS[format], headers={"Cache-Control": "max-age=3600"})


@router.get(
    "/api/captures/{capture_id}/{label}/jxl",
    tags=["images"],
    response_class=Response,
    responses={200: {"content": {"image/jxl": {}}}, **NOT_FOUND, **NEEDS_LOGIN},
)
def jxl(request: Request, capture_id: CaptureId, label: Label, _: Caller = Depends(api_reader)):
    """The stored JPEG XL file itself, as a download."""
    _, path = _file(request, capture_id, label, "path", ".jxl")
    name = f"{label}-{path.name}"
    return Response(
        path.read_bytes(), media_type="image/jxl", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )


@router.get("/api/captures/{capture_id}/{label}/metadata", tags=["images"], responses={**NOT_FOUND, **NEEDS_LOGIN})
def metadata(request: Request, capture_id: CaptureId, label: Label, _: Caller = Depends(api_reader)):
    """The CamEvent of that image (fgc.image.stored.v1 data), as a download."""
    data, path = _file(request, capture_id, label, "path", ".jxl")
    name = f"{label}-{path.stem}.json"
    return JSONResponse(data, headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get("/api/trace/{capture_id}", tags=["captures"], responses={**NOT_FOUND, **NEEDS_LOGIN, **STORE_DOWN})
def trace(request: Request, capture_id: CaptureId, _: Caller = Depends(api_reader)) -> dict[str, Any]:
    """Every recorded event of one capture, from the motor command to the last stored image, with the time
    between steps."""
    try:
        found = request.app.state.dash.store.trace(capture_id)
    except StoreUnavailable as exc:
        raise _store_down(exc) from None
    if found is None:
        raise HTTPException(404, f"no events of capture {capture_id!r} in the store")
    return found


# ---- login and controls -----------------------------------------------------------------------------
class Login(BaseModel):
    model_config = ConfigDict(extra="forbid")
    password: str = Field(min_length=1, max_length=256)


@router.post("/api/login", tags=["login"], responses={401: {}, 403: {}, 429: {}})
def login(request: Request, body: Login, response: Response) -> dict[str, Any]:
    """Log in as the operator; sets the session cookie (HttpOnly, SameSite=Strict) and returns the CSRF token."""
    dash = request.app.state.dash
    client = login_client(request, dash.limiter)
    if not dash.sessions.check_password(body.password):
        dash.limiter.failed(client)
        raise HTTPException(401, "wrong password")
    cookie, session = dash.sessions.issue()
    set_session_cookie(response, cookie, dash.settings.session_max_age_s, dash.tls is not None)
    return {"user": session.user, "csrf": session.csrf}


@router.post("/api/logout", tags=["login"])
def logout(request: Request, response: Response) -> dict[str, Any]:
    """End this session on the server (the cookie, kept or copied, no longer logs in) and drop the cookie."""
    dash = request.app.state.dash
    end_session(request, response, dash.sessions, dash.tls is not None)
    return {"logged_in": False}


@router.get("/api/session", tags=["login"])
def session(request: Request) -> dict[str, Any]:
    """Whether this browser is logged in (and its CSRF token), and whether reads need a login."""
    from .access import caller_of

    c = caller_of(request)
    return {
        "logged_in": c.session is not None,
        "user": c.user if c.operator else None,
        "csrf": c.session.csrf if c.session else None,
        "reads_open": request.app.state.dash.reads_open,
    }


class Point(BaseModel):
    model_config = ConfigDict(extra="forbid")
    heading: float = Field(ge=control.HEADING_MIN, lt=control.HEADING_MAX, description="heading in degrees, [0, 360)")


class Interval(BaseModel):
    model_config = ConfigDict(extra="forbid")
    seconds: float = Field(gt=0, le=control.MAX_INTERVAL_S, description="seconds from one capture to the next move")


class ControlAnswer(BaseModel):
    correlation_id: str
    accepted: bool
    reason: str | None = None
    applied: dict[str, Any] | None = None


CONTROL: Responses = {
    401: {"description": "not logged in"},
    403: {"description": "Origin or CSRF token check failed"},
    504: {"description": "the scheduler did not answer"},
}


def _send(request: Request, caller: Caller, build: Callable[[], dict[str, Any]]) -> ControlAnswer:
    """Build the request with fgc_common.control's builders, send it, return the scheduler's answer."""
    try:
        answer = request.app.state.dash.controls.send(build(), caller.user)
    except RequestError as exc:  # the body's bounds are the schema's: reached only if the two drift
        raise HTTPException(422, str(exc)) from None
    except ControlUnavailable as exc:
        raise HTTPException(504, str(exc)) from None
    return ControlAnswer(**{k: answer.get(k) for k in ("correlation_id", "accepted", "reason", "applied")})


@router.post("/api/control/pause", tags=["controls"], responses=CONTROL)
def pause(request: Request, caller: Caller = Depends(operator)) -> ControlAnswer:
    """Stop capturing (the scheduler's answer: accepted, or the reason it was rejected)."""
    return _send(request, caller, control.pause)


@router.post("/api/control/resume", tags=["controls"], responses=CONTROL)
def resume(request: Request, caller: Caller = Depends(operator)) -> ControlAnswer:
    return _send(request, caller, control.resume)


@router.post("/api/control/scan", tags=["controls"], responses=CONTROL)
def scan(request: Request, caller: Caller = Depends(operator)) -> ControlAnswer:
    """Control code 0: ping-pong through the scan grid."""
    return _send(request, caller, control.scan)


@router.post("/api/control/point", tags=["controls"], responses=CONTROL)
def point(request: Request, body: Point, caller: Caller = Depends(operator)) -> ControlAnswer:
    """Control code 1: yaw to the heading, pitch held (the scheduler rejects a heading outside its yaw limits)."""
    return _send(request, caller, lambda: control.point(body.heading))


@router.post("/api/control/interval", tags=["controls"], responses=CONTROL)
def interval(request: Request, body: Interval, caller: Caller = Depends(operator)) -> ControlAnswer:
    return _send(request, caller, lambda: control.interval(body.seconds))


# ---- health and metrics -----------------------------------------------------------------------------
@router.get("/healthz", tags=["health"], responses={503: {"description": "bus down or store unreadable"}})
def healthz(request: Request) -> JSONResponse:
    """200 when the viewer connection is up and the store is readable, else 503 with which one failed."""
    h = request.app.state.dash.health()
    return JSONResponse(h, status_code=200 if h["bus"] and h["store"] else 503)


@router.get("/metrics", tags=["health"], response_class=Response, responses={**NEEDS_LOGIN})
def metrics(request: Request, _: Caller = Depends(api_reader)) -> Response:
    """Prometheus text format: captures per camera, encode time, errors by code, services up, spool and disk."""
    dash = request.app.state.dash
    body = dash.metrics.render(dash.snapshot(), dash.bus.connected.is_set())
    return Response(body, media_type="text/plain; version=0.0.4; charset=utf-8")


def dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)
