"""The FastAPI application: routers, templates, static files, and the error handlers."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates

from fgc_common import __version__

from .access import LoginRequired

if TYPE_CHECKING:
    from .service import Dashboard

log = logging.getLogger("fgc.dashboard.app")
HERE = Path(__file__).parent
templates = Jinja2Templates(directory=HERE / "templates")


def _fmt_ms(ms: int | None) -> str:
    from fgc_common.clock import rfc3339_ms

    return "" if ms is None else rfc3339_ms(int(ms)).replace("T", " ").replace("Z", " UTC")


templates.env.filters["ms"] = _fmt_ms


def create_app(dash: Dashboard) -> FastAPI:
    from . import api, pages, stream

    app = FastAPI(
        title="fgc dashboard",
        version=__version__,
        description="Live status, coverage, captures, traces and controls of one fgc rig. "
        "Reads the bus and the recorder's store; steers only through control/set.",
    )
    app.state.dash = dash
    app.mount("/static", StaticFiles(directory=HERE / "static"), name="static")
    app.include_router(api.router)
    app.include_router(stream.router)
    app.include_router(pages.router)

    @app.exception_handler(LoginRequired)
    async def _login_first(request: Request, exc: LoginRequired):
        return RedirectResponse(f"/login?next={quote(request.url.path)}", status_code=303)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):  # a bug: logged with its traceback
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}"}, status_code=500)

    return app
