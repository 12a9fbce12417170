"""The site dashboard's JSON API under /api/ (OpenAPI at /docs), the live stream, /healthz and /metrics."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request, Response
from fastapi.responses import JSONResponse, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from dashboard.access import end_session, login_client, set_session_cookie
from dashboard.captures import CaptureFilters, Paging, api_filters, api_paging
from dashboard.images import FORMATS
from fgc_common import registry

from .access import Caller, api_reader, caller_of, check_password, operator
from .controls import ControlError, request_data
from .fleet import SORT_KEYS, select
from .objects import ObjectMissing
from .store import StoreUnavailable

router = APIRouter()
Responses = dict[int | str, dict[str, Any]]
RigName = Annotated[str, Path(pattern=registry.RIG_NAME_PATTERN, description="a rig name")]
CaptureId = Annotated[str, Path(pattern=registry.CAPTURE_ID_PATTERN, description="a capture id")]
Label = Annotated[str, Path(pattern=registry.LABEL_PATTERN, description="a camera label")]
NOT_FOUND: Responses = {404: {"description": "no such rig, capture, camera or object"}}
NEEDS_LOGIN: Responses = {401: {"description": "login required"}}
STORE_DOWN: Responses = {503: {"description": "the site's PostgreSQL cannot be read"}}
SSE: Responses = {200: {"content": {"text/event-stream": {}}}}
SPANS = {"1h": 3600, "6h": 6 * 3600, "24h": 86400, "7d": 7 * 86400}
BUCKETS = 60


def dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=str)


def _down(exc: StoreUnavailable) -> HTTPException:
    return HTTPException(503, f"site database unavailable: {exc}")


# ---- the fleet ------------------------------------------------------------------------------------
@router.get("/api/fleet", tags=["fleet"], responses={**NEEDS_LOGIN})
def fleet(
    request: Request,
    sort: Annotated[str, Query(pattern="^(" + "|".join(SORT_KEYS) + ")$")] = "rig",
    desc: bool = False,
    q: Annotated[str, Query(max_length=32, description="rig name contains")] = "",
    state: Annotated[Literal["", "online", "offline"], Query()] = "",
    caller: Caller = Depends(api_reader),
) -> dict[str, Any]:
    """A row a rig: online (and since when silent), scheduler mode and phase, last capture, captures per
    hour, uplink lag, disk free, errors of the last hour; sorted and filtered."""
    dash = request.app.state.dash
    rows = select(dash.rows(fresh=True), sort=sort, desc=desc, q=q, state=state)
    for r in rows:
        r["may_steer"] = caller.may_steer(r["rig"])
    return {"rigs": rows, "store": dash.store_ok, "bus": dash.bus.connected.is_set()}


@router.get("/api/fleet/stream", tags=["fleet"], response_class=StreamingResponse, responses=SSE)
async def fleet_stream(request: Request, caller: Caller = Depends(api_reader)) -> StreamingResponse:
    """text/event-stream of `fleet` events (the rows of /api/fleet, unsorted) every stream period, and at once
    when a rig turns online or offline."""
    dash = request.app.state.dash

    async def gen() -> AsyncIterator[str]:
        yield "retry: 2000\n\n"
        seen = -1
        while not (dash.stopping.is_set() or await request.is_disconnected()):
            rows = await asyncio.to_thread(dash.rows)
            for r in rows:
                r["may_steer"] = caller.may_steer(r["rig"])
            yield f"event: fleet\ndata: {dumps({'rigs': rows, 'store': dash.store_ok})}\n\n"
            seen = dash.version
            await asyncio.to_thread(_wait_change, dash, seen, dash.settings.stream_period_s)

    return StreamingResponse(gen(), media_type="text/event-stream", headers={"Cache-Control": "no-store"})


def _wait_change(dash, seen: int, timeout: float) -> None:
    with dash.changed:
        if dash.version == seen and not dash.stopping.is_set():
            dash.changed.wait(timeout)


@router.get("/api/rigs/{rig}", tags=["fleet"], responses={**NOT_FOUND, **NEEDS_LOGIN})
def rig(request: Request, rig: RigName, caller: Caller = Depends(api_reader)) -> dict[str, Any]:
    """One rig: its fleet row, its live overview (the rig dashboard's read model, fed by the bridged events),
    its uplink cursors at the site."""
    dash = request.app.state.dash
    if not dash.known_rig(rig):
        raise HTTPException(404, f"no rig {rig!r} at this site")
    row = next((r for r in dash.rows(fresh=True) if r["rig"] == rig), None)
    try:
        progress = dash.store.progress(rig)
    except StoreUnavailable:
        progress = None
    return {"rig": rig, "row": row, "may_steer": caller.may_steer(rig), "progress": progress, **dash.rig_snapshot(rig)}


@router.get("/api/rigs/{rig}/history", tags=["fleet"], responses={**NOT_FOUND, **NEEDS_LOGIN, **STORE_DOWN})
def history(
    request: Request, rig: RigName, span: Literal["1h", "6h", "24h", "7d"] = "24h", _: Caller = Depends(api_reader)
) -> dict[str, Any]:
    """From PostgreSQL, in 60 buckets over the span: captures, errors, missing events (gaps), the uplink's lag."""
    from fgc_common.clock import unix_ms

    try:
        return request.app.state.dash.store.history(rig, SPANS[span], BUCKETS, unix_ms())
    except StoreUnavailable as exc:
        raise _down(exc) from None


# ---- captures across rigs ---------------------------------------------------------------------------
def urls(rig: str, capture_id: str, files: list[dict[str, Any]]) -> list[dict[str, Any]]:
    base = f"/api/captures/{rig}/{capture_id}"
    out = []
    for f in files:
        lb = f["label"]
        has_thumb = f.get("thumb", f.get("key_thumb") is not None)
        out.append(
            {k: v for k, v in f.items() if not k.startswith("key_")}
            | {
                "urls": {
                    "thumbnail": f"{base}/{lb}/thumbnail" if has_thumb else None,
                    "png": f"{base}/{lb}/image?format=png",
                    "jpeg": f"{base}/{lb}/image?format=jpeg",
                    "jxl": f"{base}/{lb}/jxl",
                    "metadata": f"{base}/{lb}/metadata",
                }
            }
        )
    return out


@router.get("/api/captures", tags=["captures"], responses={**NEEDS_LOGIN, **STORE_DOWN, 422: {}})
def captures(
    request: Request,
    rig: Annotated[str | None, Query(pattern=registry.RIG_NAME_PATTERN, description="one rig's only")] = None,
    f: CaptureFilters = Depends(api_filters),
    paging: Paging = Depends(api_paging),
    _: Caller = Depends(api_reader),
) -> dict[str, Any]:
    """One page of every rig's captures at the site, newest first."""
    try:
        page = request.app.state.dash.store.captures(f, rig, paging.offset, paging.limit)
    except StoreUnavailable as exc:
        raise _down(exc) from None
    for item in page["items"]:
        item["files"] = urls(item["rig"], item["capture_id"], item["files"])
        item["trace_url"] = f"/api/trace/{item['rig']}/{item['capture_id']}"
    return page | paging.links(page["total"])


@router.get("/api/captures/{rig}/{capture_id}", tags=["captures"], responses={**NOT_FOUND, **STORE_DOWN})
def capture(request: Request, rig: RigName, capture_id: CaptureId, _: Caller = Depends(api_reader)) -> dict[str, Any]:
    """One capture: where and when it was triggered, each camera's image with its S3 keys' downloads."""
    try:
        cap = request.app.state.dash.store.capture(rig, capture_id)
    except StoreUnavailable as exc:
        raise _down(exc) from None
    if cap is None:
        raise HTTPException(404, f"no capture {capture_id!r} of {rig} at the site")
    cap["files"] = urls(rig, capture_id, cap["files"])
    return cap


def _image(request: Request, rig: str, capture_id: str, label: str) -> dict[str, Any]:
    try:
        img = request.app.state.dash.store.image(rig, capture_id, label)
    except StoreUnavailable as exc:
        raise _down(exc) from None
    if img is None:
        raise HTTPException(404, f"no image of camera {label!r} for {rig}/{capture_id} at the site")
    return img


def _object(request: Request, key: str | None) -> bytes:
    if not key:
        raise HTTPException(404, "that object was never made")
    try:
        return request.app.state.dash.objects.read(key)
    except ObjectMissing as exc:
        raise HTTPException(404, f"not in the S3 store (not uploaded yet?): {exc}") from None


IMAGE: Responses = {200: {"content": {"image/jpeg": {}, "image/png": {}}}}


@router.get(
    "/api/captures/{rig}/{capture_id}/{label}/thumbnail",
    tags=["images"],
    response_class=Response,
    responses={**IMAGE, **NOT_FOUND},
)
def thumbnail(request: Request, rig: RigName, capture_id: CaptureId, label: Label, _: Caller = Depends(api_reader)):
    """The encoder-worker's JPEG thumbnail, from the S3 store."""
    img = _image(request, rig, capture_id, label)
    body = _object(request, img["key_thumb"])
    return Response(body, media_type="image/jpeg", headers={"Cache-Control": "max-age=3600"})


@router.get(
    "/api/captures/{rig}/{capture_id}/{label}/image",
    tags=["images"],
    response_class=Response,
    responses={**IMAGE, **NOT_FOUND, 422: {}},
)
def image(
    request: Request,
    rig: RigName,
    capture_id: CaptureId,
    label: Label,
    format: Annotated[Literal["png", "jpeg"], Query(description="the browser cannot show JPEG XL")] = "png",
    _: Caller = Depends(api_reader),
):
    """The full image, its .jxl from the S3 store decoded on the server (a bounded cache, least recently used out)."""
    img = _image(request, rig, capture_id, label)
    try:
        body = request.app.state.dash.objects.rendered(img["key_jxl"], img["sha256"], img["pixel_format"], format)
    except ObjectMissing as exc:
        raise HTTPException(404, f"not in the S3 store (not uploaded yet?): {exc}") from None
    except (ValueError, RuntimeError) as exc:
        raise HTTPException(422, f"cannot decode {img['key_jxl']}: {exc}") from None
    return Response(body, media_type=FORMATS[format], headers={"Cache-Control": "max-age=3600"})


@router.get(
    "/api/captures/{rig}/{capture_id}/{label}/jxl",
    tags=["images"],
    response_class=Response,
    responses={200: {"content": {"image/jxl": {}}}, **NOT_FOUND},
)
def jxl(request: Request, rig: RigName, capture_id: CaptureId, label: Label, _: Caller = Depends(api_reader)):
    """The JPEG XL file as the rig wrote it (the S3 store checked its sha256 on upload), as a download."""
    img = _image(request, rig, capture_id, label)
    body = _object(request, img["key_jxl"])
    name = img["key_jxl"].replace("/", "-")
    return Response(body, media_type="image/jxl", headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get("/api/captures/{rig}/{capture_id}/{label}/metadata", tags=["images"], responses=NOT_FOUND)
def metadata(request: Request, rig: RigName, capture_id: CaptureId, label: Label, _: Caller = Depends(api_reader)):
    """The CamEvent of that image (its sidecar in the S3 store), as a download."""
    img = _image(request, rig, capture_id, label)
    body = _object(request, img["key_sidecar"])
    name = img["key_sidecar"].replace("/", "-")
    return Response(
        body, media_type="application/json", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )


@router.get("/api/trace/{rig}/{capture_id}", tags=["captures"], responses={**NOT_FOUND, **STORE_DOWN})
def trace(request: Request, rig: RigName, capture_id: CaptureId, _: Caller = Depends(api_reader)) -> dict[str, Any]:
    """Every event of one capture at the site, from the motor command to the last stored image."""
    try:
        found = request.app.state.dash.store.trace(rig, capture_id)
    except StoreUnavailable as exc:
        raise _down(exc) from None
    if found is None:
        raise HTTPException(404, f"no events of capture {capture_id!r} of {rig} at the site")
    return found


@router.get("/api/coverage", tags=["captures"], responses={**NEEDS_LOGIN, **STORE_DOWN})
def coverage(
    request: Request,
    rig: Annotated[str | None, Query(pattern=registry.RIG_NAME_PATTERN)] = None,
    _: Caller = Depends(api_reader),
) -> dict[str, Any]:
    """Each rig's scan grid as rows of pitch × columns of yaw, each cell its latest image of each camera."""
    from .mosaic import mosaics

    try:
        return {"rigs": mosaics(request.app.state.dash.store.coverage(rig))}
    except StoreUnavailable as exc:
        raise _down(exc) from None


# ---- login and remote operation ---------------------------------------------------------------------
class Login(BaseModel):
    model_config = ConfigDict(extra="forbid")
    account: str = Field(min_length=1, max_length=32)
    password: str = Field(min_length=1, max_length=256)


@router.post("/api/login", tags=["login"], responses={401: {}, 403: {}, 429: {}})
def login(request: Request, body: Login, response: Response) -> dict[str, Any]:
    """Log in as an operator account; sets the session cookie (HttpOnly, SameSite=Strict), returns the CSRF token."""
    dash = request.app.state.dash
    client = login_client(request, dash.limiter)
    acc = dash.settings.account(body.account)
    if acc is None or not check_password(dash.passwords.get(acc.name, ""), body.password):
        dash.limiter.failed(client)
        raise HTTPException(401, "wrong account or password")
    cookie, session = dash.sessions.issue(acc.name)
    set_session_cookie(response, cookie, dash.settings.session_max_age_s, dash.tls is not None)
    return {"user": acc.name, "rigs": acc.rigs, "csrf": session.csrf}


@router.post("/api/logout", tags=["login"])
def logout(request: Request, response: Response) -> dict[str, Any]:
    """Ends the session on the server too: a copied cookie stops working."""
    dash = request.app.state.dash
    end_session(request, response, dash.sessions, dash.tls is not None)
    return {"logged_in": False}


@router.get("/api/session", tags=["login"])
def session(request: Request) -> dict[str, Any]:
    """Whether this browser is logged in, as which account, the rigs it may steer, and its CSRF token."""
    c = caller_of(request)
    return {
        "logged_in": c.account is not None,
        "user": c.account.name if c.account else None,
        "rigs": c.account.rigs if c.account else [],
        "csrf": c.session.csrf if c.session else None,
        "reads_open": request.app.state.dash.reads_open,
    }


class Control(BaseModel):
    model_config = ConfigDict(extra="forbid")
    rigs: list[Annotated[str, Field(pattern=registry.RIG_NAME_PATTERN)]] = Field(min_length=1, max_length=500)
    action: Literal["scan", "point", "pause", "resume", "interval"]
    heading: float | None = Field(None, ge=0, lt=360, description="point: heading in degrees, [0, 360)")
    seconds: float | None = Field(None, gt=0, le=86400, description="interval: seconds between captures")


CONTROL: Responses = {
    401: {"description": "not logged in"},
    403: {"description": "Origin or CSRF check failed"},
    422: {"description": "a bad request; nothing was sent"},
}


@router.post("/api/control", tags=["controls"], responses=CONTROL)
def control(request: Request, body: Control, caller: Caller = Depends(operator)) -> dict[str, Any]:
    """One control request to each rig named; per rig: accepted, rejected (the rig's reason), refused (this
    account may not steer it: nothing sent), unsent, no answer (and when it expires) or expired."""
    assert caller.account is not None
    try:
        data = request_data(body.action, body.heading, body.seconds)
        req = request.app.state.dash.controls.send(caller.account, body.rigs, data)
    except ControlError as exc:
        raise HTTPException(422, str(exc)) from None
    from fgc_common.clock import unix_ms

    return req.view(unix_ms())


@router.get("/api/control/requests", tags=["controls"])
def requests(request: Request, _: Caller = Depends(api_reader)) -> dict[str, Any]:
    """The latest control requests sent from this dashboard and each rig's answer so far."""
    return {"requests": request.app.state.dash.controls.recent()}


# ---- health and metrics -----------------------------------------------------------------------------
@router.get("/healthz", tags=["health"], responses={503: {"description": "bus, PostgreSQL or S3 down"}})
def healthz(request: Request) -> JSONResponse:
    h = request.app.state.dash.health()
    return JSONResponse(h, status_code=200 if h["bus"] and h["store"] and h["s3"] else 503)


@router.get("/metrics", tags=["health"], response_class=Response, responses=NEEDS_LOGIN)
def metrics(request: Request, _: Caller = Depends(api_reader)) -> Response:
    """Prometheus text: per rig online, silence, captures/hour, uplink lag, disk free, errors."""
    dash = request.app.state.dash
    body = dash.metrics.render(dash.rows(fresh=True), dash.bus.connected.is_set(), dash.store_ok)
    return Response(body, media_type="text/plain; version=0.0.4; charset=utf-8")
