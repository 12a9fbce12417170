"""The FastAPI application: routers, templates, static files, and the error handlers."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING
from urllib.parse import quote

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from fgc_common import __version__

from .access import LoginRequired
from .templating import HERE, templates
from .web_safety import security_headers

if TYPE_CHECKING:
    from .service import Dashboard

log = logging.getLogger("fgc.dashboard.app")


class SecurityHeaders:
    """Adds the CSP, X-Frame-Options, nosniff, Referrer-Policy (and HSTS over TLS) to every response,
    error pages, redirects, static files and the Host refusal included."""

    def __init__(self, app: ASGIApp, tls: bool):
        self.app = app
        self.tls = tls

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = security_headers(scope.get("path", ""), self.tls)
        names = {k for k, _ in extra}

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                kept = [(k, v) for k, v in message.get("headers", []) if k.lower() not in names]
                message = {**message, "headers": kept + extra}
            await send(message)

        await self.app(scope, receive, with_headers)


def create_app(dash: Dashboard) -> FastAPI:
    from . import api, pages, stream

    app = FastAPI(
        title="fgc dashboard",
        version=__version__,
        description="Live status, coverage, captures, traces and controls of one fgc rig. "
        "Reads the bus and the recorder's store; steers only through control/set.",
        docs_url=None,  # our own /docs below: Swagger UI without an inline script
        redoc_url=None,
    )
    app.state.dash = dash
    # SecurityHeaders, added last, is the outermost: its headers reach even the Host refusal
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=dash.allowed_hosts, www_redirect=False)
    app.add_middleware(SecurityHeaders, tls=dash.tls is not None)
    app.mount("/static", StaticFiles(directory=HERE / "static"), name="static")
    app.include_router(api.router)
    app.include_router(stream.router)
    app.include_router(pages.router)

    @app.get("/docs", include_in_schema=False, response_class=HTMLResponse)
    def _docs(request: Request):
        return templates.TemplateResponse(request, "docs.html", {})

    @app.exception_handler(LoginRequired)
    async def _login_first(request: Request, exc: LoginRequired):
        return RedirectResponse(f"/login?next={quote(request.url.path)}", status_code=303)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):  # a bug: logged with its traceback
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}"}, status_code=500)

    return app
