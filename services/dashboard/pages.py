"""The HTML pages: server-rendered Jinja2 templates; the overview, tail and controls add a little plain JS."""

from __future__ import annotations

from typing import Annotated, Any
from urllib.parse import urlencode

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request
from fastapi.responses import HTMLResponse
from markupsafe import Markup

from fgc_common import registry
from recorder import query

from .access import Caller, caller_of, page_reader
from .api import parse_ms
from .store import StoreUnavailable
from .templating import templates
from .web_safety import local_target, script_json

router = APIRouter(include_in_schema=False)
PAGE_SIZE = 20
CaptureId = Annotated[str, Path(pattern=registry.CAPTURE_ID_PATTERN)]


def render(request: Request, name: str, caller: Caller | None, status: int = 200, **ctx: Any) -> HTMLResponse:
    dash = request.app.state.dash
    ctx.update(
        request=request,
        rig=dash.rig,
        caller=caller,
        logged_in=bool(caller and caller.session),
        csrf=caller.session.csrf if caller and caller.session else "",
        page_name=name.removesuffix(".html"),
    )
    return templates.TemplateResponse(request, name, ctx, status_code=status)


@router.get("/", response_class=HTMLResponse)
def overview(request: Request, caller: Caller = Depends(page_reader)):
    snap = request.app.state.dash.snapshot()
    # Markup: already escaped for the <script> data block (no "<" left to end it), not for HTML text
    return render(request, "overview.html", caller, snapshot_json=Markup(script_json(snap)), snap=snap)


@router.get("/coverage", response_class=HTMLResponse)
def coverage(request: Request, fragment: bool = False, caller: Caller = Depends(page_reader)):
    cov = request.app.state.dash.coverage()
    return render(request, "_coverage.html" if fragment else "coverage.html", caller, cov=cov)


def _bounded(kind, text: str, lo: float, hi: float, name: str):
    if not text:
        return None
    value = kind(text)  # ValueError names the bad text
    if not lo <= value <= hi:  # also false for NaN
        raise ValueError(f"{name} {text!r} outside [{lo:g}, {hi:g}]")
    return value


@router.get("/captures", response_class=HTMLResponse)
def captures(
    request: Request,
    since: Annotated[str, Query(max_length=64)] = "",
    until: Annotated[str, Query(max_length=64)] = "",
    camera: Annotated[str, Query(max_length=32)] = "",
    grid_index: Annotated[str, Query(max_length=12)] = "",
    yaw: Annotated[str, Query(max_length=24)] = "",
    pitch: Annotated[str, Query(max_length=24)] = "",
    offset: Annotated[int, Query(ge=0)] = 0,
    caller: Caller = Depends(page_reader),
):
    form = {"since": since, "until": until, "camera": camera, "grid_index": grid_index, "yaw": yaw, "pitch": pitch}
    error, page = None, None
    try:
        filters = {
            "since_ms": parse_ms(since or None),
            "until_ms": parse_ms(until or None),
            "label": camera or None,
            "grid_index": _bounded(int, grid_index, 0, 1_000_000, "grid index"),
            "yaw_deg": _bounded(float, yaw, -1e6, 1e6, "yaw"),
            "pitch_deg": _bounded(float, pitch, -1e6, 1e6, "pitch"),
        }
        page = request.app.state.dash.store.page(**filters, offset=offset, limit=PAGE_SIZE)
    except (query.QueryError, ValueError, OverflowError) as exc:
        error = str(exc)
    except StoreUnavailable as exc:
        error = f"the event store cannot be read: {exc}"
    qs = urlencode({k: v for k, v in form.items() if v})
    return render(
        request,
        "captures.html",
        caller,
        form=form,
        page=page,
        error=error,
        qs=qs,
        size=PAGE_SIZE,
        labels=[c["label"] for c in request.app.state.dash.snapshot()["cameras"]],
    )


@router.get("/captures/{capture_id}", response_class=HTMLResponse)
def capture(request: Request, capture_id: CaptureId, caller: Caller = Depends(page_reader)):
    try:
        cap = request.app.state.dash.store.capture(capture_id)
    except StoreUnavailable as exc:
        raise HTTPException(503, str(exc)) from None
    if cap is None:
        return render(request, "missing.html", caller, status=404, what=f"capture {capture_id}")
    return render(request, "capture.html", caller, cap=cap)


@router.get("/trace/{capture_id}", response_class=HTMLResponse)
def trace(request: Request, capture_id: CaptureId, caller: Caller = Depends(page_reader)):
    try:
        tr = request.app.state.dash.store.trace(capture_id)
    except StoreUnavailable as exc:
        raise HTTPException(503, str(exc)) from None
    if tr is None:
        return render(request, "missing.html", caller, status=404, what=f"events of capture {capture_id}")
    return render(request, "trace.html", caller, tr=tr)


@router.get("/tail", response_class=HTMLResponse)
def tail(
    request: Request,
    type: Annotated[str, Query(max_length=64)] = "",
    topic: Annotated[str, Query(max_length=256)] = "",
    source: Annotated[str, Query(max_length=128)] = "",
    caller: Caller = Depends(page_reader),
):
    return render(request, "tail.html", caller, f={"type": type, "topic": topic, "source": source})


@router.get("/controls", response_class=HTMLResponse)
def controls(request: Request, caller: Caller = Depends(page_reader)):
    snap = request.app.state.dash.snapshot()
    return render(request, "controls.html", caller, snap=snap)


@router.get("/login", response_class=HTMLResponse)
def login(request: Request, next: Annotated[str, Query(max_length=256)] = "/"):
    target = local_target(next)
    return render(
        request,
        "login.html",
        caller_of(request),
        next=target,
        password_file=request.app.state.dash.settings.login_password_file,
    )
