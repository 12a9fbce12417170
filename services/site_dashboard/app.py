"""The FastAPI application of the site dashboard: routers, templates, static files, security headers."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING
from urllib.parse import quote

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware

from dashboard.access import LoginRequired
from dashboard.app import SecurityHeaders
from dashboard.templating import HERE as RIG_DASHBOARD
from fgc_common import __version__

from .templating import HERE

if TYPE_CHECKING:
    from .service import SiteDashboard

log = logging.getLogger("fgc.site_dashboard.app")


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

    # as on the rig dashboard: the Host check, then (outermost) the CSP and the other headers on every response
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=dash.allowed_hosts, www_redirect=False)
    app.add_middleware(SecurityHeaders, tls=dash.tls is not None)

    @app.exception_handler(LoginRequired)
    async def _login_first(request: Request, exc: LoginRequired):
        return RedirectResponse(f"/login?next={quote(request.url.path)}", status_code=303)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}"}, status_code=500)

    return app
