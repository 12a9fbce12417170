"""The FastAPI application: routers, templates, static files, and the error handlers.

`web_app` is the frame both dashboards share (the Host check, the security headers, the login redirect,
the logged 500); it knows the service it serves only as `Served`, so no app imports its service.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any, Protocol
from urllib.parse import quote

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from fgc_common import __version__

from .access import LoginRequired
from .serving import TlsPair
from .templating import HERE, templates
from .web_safety import security_headers

log = logging.getLogger("fgc.dashboard.app")


class Served(Protocol):
    """What the app needs of the service it serves; the routes reach the rest through app.state.dash."""

    @property
    def allowed_hosts(self) -> Sequence[str]: ...

    @property
    def tls(self) -> TlsPair | None: ...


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


def web_app(dash: Served, name: str, title: str, description: str, **fastapi: Any) -> FastAPI:
    """A FastAPI app serving `dash` (as app.state.dash) behind the Host check and the security headers;
    a LoginRequired becomes the redirect to /login, any other exception a logged 500."""
    app = FastAPI(title=title, version=__version__, description=description, **fastapi)
    app.state.dash = dash
    # SecurityHeaders, added last, is the outermost: its headers reach even the Host refusal
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(dash.allowed_hosts), www_redirect=False)
    app.add_middleware(SecurityHeaders, tls=dash.tls is not None)
    app_log = logging.getLogger(f"fgc.{name}.app")

    @app.exception_handler(LoginRequired)
    async def _login_first(request: Request, exc: LoginRequired):
        return RedirectResponse(f"/login?next={quote(request.url.path)}", status_code=303)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):  # a bug: logged with its traceback
        app_log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}"}, status_code=500)

    return app


def create_app(dash: Served) -> FastAPI:
    from . import api, pages, stream

    app = web_app(
        dash,
        "dashboard",
        "fgc dashboard",
        "Live status, coverage, captures, traces and controls of one fgc rig. "
        "Reads the bus and the recorder's store; steers only through control/set.",
        docs_url=None,  # our own /docs below: Swagger UI without an inline script
        redoc_url=None,
    )
    app.mount("/static", StaticFiles(directory=HERE / "static"), name="static")
    app.include_router(api.router)
    app.include_router(stream.router)
    app.include_router(pages.router)

    @app.get("/docs", include_in_schema=False, response_class=HTMLResponse)
    def _docs(request: Request):
        return templates.TemplateResponse(request, "docs.html", {})

    return app
