"""The FastAPI application of the site dashboard: routers, templates, static files, security headers."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING
from urllib.parse import quote

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from dashboard.access import LoginRequired
from dashboard.templating import HERE as RIG_DASHBOARD
from fgc_common import __version__

from .templating import HERE

if TYPE_CHECKING:
    from .service import SiteDashboard

log = logging.getLogger("fgc.site_dashboard.app")

# every response: no sniffing, no framing, scripts and styles from this origin only (the pages have no
# inline script: the initial data is a JSON island, read by site.js), no referrer to other sites
HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "same-origin",
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'self'",
}


def create_app(dash: SiteDashboard) -> FastAPI:
    from . import api, pages

    app = FastAPI(
        title="fgc site dashboard",
        version=__version__,
        description="Every rig of the site: live state from the central broker, history and captures from the "
        "site's PostgreSQL and S3 store, control requests per rig with per-rig rights.",
    )
    app.state.dash = dash
    app.mount("/static", StaticFiles(directory=RIG_DASHBOARD / "static"), name="static")  # the rig dashboard's CSS
    app.mount("/site-static", StaticFiles(directory=HERE / "static"), name="site-static")
    app.include_router(api.router)
    app.include_router(pages.router)

    @app.middleware("http")
    async def _headers(request: Request, call_next):
        response = await call_next(request)
        for k, v in HEADERS.items():
            response.headers.setdefault(k, v)
        return response

    @app.exception_handler(LoginRequired)
    async def _login_first(request: Request, exc: LoginRequired):
        return RedirectResponse(f"/login?next={quote(request.url.path)}", status_code=303)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}"}, status_code=500)

    return app
