"""The HTML pages: server-rendered Jinja2 templates (autoescaped); site.js adds the live fleet, sorting,
filtering, login and the control forms. Plots are SVG made on the server (plots.py)."""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request
from fastapi.responses import HTMLResponse

from dashboard.captures import FORM_ERRORS, PAGE_SIZE, CaptureForm, Row, Table, page_form
from dashboard.web_safety import local_target, script_json
from fgc_common import registry
from fgc_common.clock import unix_ms
from fgc_common.site_registry import RIG_NAME

from . import plots
from .access import Caller, page_reader
from .api import BUCKETS, SPANS, dumps, urls
from .fleet import select
from .mosaic import mosaics
from .store import StoreUnavailable
from .templating import templates

router = APIRouter(include_in_schema=False)
RigName = Annotated[str, Path(pattern=registry.RIG_NAME_PATTERN)]
CaptureId = Annotated[str, Path(pattern=registry.CAPTURE_ID_PATTERN)]


def render(request: Request, name: str, caller: Caller | None, status: int = 200, **ctx: Any) -> HTMLResponse:
    ctx.update(
        request=request,
        site=request.app.state.dash.site.name,
        caller=caller,
        logged_in=bool(caller and caller.account),
        user=caller.user if caller and caller.account else "",
        csrf=caller.session.csrf if caller and caller.session else "",
        page_name=name.removesuffix(".html"),
    )
    return templates.TemplateResponse(request, name, ctx, status_code=status)


@router.get("/", response_class=HTMLResponse)
def fleet(
    request: Request,
    sort: Annotated[str, Query(max_length=32)] = "rig",
    desc: bool = False,
    q: Annotated[str, Query(max_length=32)] = "",
    state: Annotated[str, Query(max_length=8)] = "",
    caller: Caller = Depends(page_reader),
):
    dash = request.app.state.dash
    rows = select(dash.rows(fresh=True), sort=sort, desc=desc, q=q, state=state)
    for r in rows:
        r["may_steer"] = caller.may_steer(r["rig"])
    form = {"sort": sort, "desc": desc, "q": q, "state": state}
    return render(
        request,
        "fleet.html",
        caller,
        rows=rows,
        form=form,
        initial=script_json(json.loads(dumps({"rigs": rows}))),  # no </script> in a rig's text
        store_ok=dash.store_ok,
        requests=dash.controls.recent(10),
    )


@router.get("/rigs/{rig}", response_class=HTMLResponse)
def rig(
    request: Request,
    rig: RigName,
    span: Annotated[str, Query(pattern="^(1h|6h|24h|7d)$")] = "24h",
    caller: Caller = Depends(page_reader),
):
    dash = request.app.state.dash
    if not dash.known_rig(rig):
        return render(request, "missing.html", caller, 404, what=f"no rig {rig!r} at this site")
    row = next((r for r in dash.rows(fresh=True) if r["rig"] == rig), None)
    snap = dash.rig_snapshot(rig)["overview"]
    svg, hist, error = {}, None, None
    try:
        hist = dash.store.history(rig, SPANS[span], BUCKETS, unix_ms())
        progress = dash.store.progress(rig)
    except StoreUnavailable as exc:
        error, progress = str(exc), []
    if hist is not None:
        svg = {
            "captures": plots.bars(hist["captures"], label="captures per bucket"),
            "errors": plots.bars(hist["errors"], label="errors per bucket", css="bar bad"),
            "gaps": plots.bars(hist["gaps"], label="events missing (gaps)", css="bar warn"),
            "lag_events": plots.line([(p["i"], p["events"]) for p in hist["lag"]], BUCKETS, label="uplink lag, events"),
            "lag_images": plots.line(
                [(p["i"], p["images"]) for p in hist["lag"]], BUCKETS, label="uplink lag, images", css="line alt"
            ),
        }
    reqs = [r for r in dash.controls.recent(50) if any(x["rig"] == rig for x in r["results"])][:10]
    return render(
        request,
        "rig.html",
        caller,
        rig=rig,
        row=row,
        snap=snap,
        svg=svg,
        hist=hist,
        span=span,
        spans=list(SPANS),
        progress=progress,
        error=error,
        may_steer=caller.may_steer(rig),
        requests=reqs,
    )


def _row(c: dict[str, Any]) -> Row:
    thumbs = [(f["label"], bool(f["thumb"])) for f in c["files"]]
    path = f"{c['rig']}/{c['capture_id']}"
    return Row(path, c["capture_id"], c["trigger_ms"], c["yaw_deg"], c["pitch_deg"], c["grid_index"], thumbs, c["rig"])


@router.get("/captures", response_class=HTMLResponse)
def captures(
    request: Request,
    rig: Annotated[str, Query(max_length=32)] = "",
    form: CaptureForm = Depends(page_form(since_default="-24h")),  # across rigs: a day unless asked
    caller: Caller = Depends(page_reader),
):
    dash = request.app.state.dash
    form = CaptureForm({**form.fields, "rig": rig}, form.offset)
    error, table = None, None
    try:
        if rig and not RIG_NAME.match(rig):
            raise ValueError(f"rig {rig!r} is not a rig name")
        page = dash.store.captures(form.filters(), rig or None, form.offset, PAGE_SIZE)
        table = Table.of(map(_row, page["items"]), page["total"], form)
    except FORM_ERRORS as exc:
        error = str(exc)
    except StoreUnavailable as exc:
        error = f"site database unavailable: {exc}"
    return render(
        request,
        "captures.html",
        caller,
        status=422 if error and table is None and "unavailable" not in error else 200,
        page=table,
        form=form.fields,
        error=error,
        rigs=dash.stats(),
    )


@router.get("/captures/{rig}/{capture_id}", response_class=HTMLResponse)
def capture(request: Request, rig: RigName, capture_id: CaptureId, caller: Caller = Depends(page_reader)):
    try:
        cap = request.app.state.dash.store.capture(rig, capture_id)
    except StoreUnavailable as exc:
        raise HTTPException(503, str(exc)) from None
    if cap is None:
        return render(request, "missing.html", caller, 404, what=f"no capture {capture_id} of {rig} at the site")
    cap["files"] = urls(rig, capture_id, cap["files"])
    return render(request, "capture.html", caller, cap=cap)


@router.get("/trace/{rig}/{capture_id}", response_class=HTMLResponse)
def trace(request: Request, rig: RigName, capture_id: CaptureId, caller: Caller = Depends(page_reader)):
    try:
        found = request.app.state.dash.store.trace(rig, capture_id)
    except StoreUnavailable as exc:
        raise HTTPException(503, str(exc)) from None
    if found is None:
        return render(request, "missing.html", caller, 404, what=f"no events of capture {capture_id} of {rig}")
    return render(request, "trace.html", caller, trace=found, rig=rig)


@router.get("/coverage", response_class=HTMLResponse)
def coverage(
    request: Request,
    rig: Annotated[str, Query(pattern=r"^[A-Za-z0-9_-]{0,32}$")] = "",
    caller: Caller = Depends(page_reader),
):
    error, grids = None, []
    try:
        grids = mosaics(request.app.state.dash.store.coverage(rig or None))
    except StoreUnavailable as exc:
        error = str(exc)
    return render(request, "coverage.html", caller, grids=grids, error=error, now_ms=unix_ms())


@router.get("/login", response_class=HTMLResponse)
def login_page(request: Request, next: Annotated[str, Query(max_length=256)] = "/"):
    return render(request, "login.html", None, next=local_target(next))
