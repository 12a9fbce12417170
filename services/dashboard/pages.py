"""The HTML pages: server-rendered Jinja2 templates; the overview, tail and controls add a little plain JS."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request
from fastapi.responses import HTMLResponse
from markupsafe import Markup

from fgc_common import registry
from recorder.catalog import Capture

from .access import Caller, caller_of, page_reader
from .captures import FORM_ERRORS, PAGE_SIZE, CaptureForm, Row, Table, page_form
from .store import StoreUnavailable
from .templating import templates
from .web_safety import local_target, script_json

router = APIRouter(include_in_schema=False)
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


def _row(c: Capture) -> Row:
    thumbs = [(label, bool(f.thumbnail_path)) for label, f in sorted(c.files.items())]
    return Row(c.capture_id, c.capture_id, c.trigger_ms, c.yaw_deg, c.pitch_deg, c.grid_index, thumbs, None, c.complete)


@router.get("/captures", response_class=HTMLResponse)
def captures(request: Request, form: CaptureForm = Depends(page_form()), caller: Caller = Depends(page_reader)):
    dash = request.app.state.dash
    error, table = None, None
    try:
        page = dash.store.page(form.filters(), form.offset, PAGE_SIZE)
        table = Table.of(map(_row, page.captures), page.total, form)
    except FORM_ERRORS as exc:
        error = str(exc)
    except StoreUnavailable as exc:
        error = f"the event store cannot be read: {exc}"
    return render(
        request,
        "captures.html",
        caller,
        form=form.fields,
        page=table,
        error=error,
        labels=[c["label"] for c in dash.snapshot()["cameras"]],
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
