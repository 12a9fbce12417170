"""The FastAPI application of the site dashboard: routers, templates, static files, security headers."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from dashboard.app import Served, web_app
from dashboard.templating import HERE as RIG_DASHBOARD

from .templating import HERE


def create_app(dash: Served) -> FastAPI:
    from . import api, pages

    # the rig dashboard's frame: the Host check, then (outermost) the CSP and the other headers on every response
    app = web_app(
        dash,
        "site_dashboard",
        "fgc site dashboard",
        "Every rig of the site: live state from the central broker, history and captures from the "
        "site's PostgreSQL and S3 store, control requests per rig with per-rig rights.",
    )
    app.mount("/static", StaticFiles(directory=RIG_DASHBOARD / "static"), name="static")  # the rig dashboard's CSS
    app.mount("/site-static", StaticFiles(directory=HERE / "static"), name="site-static")
    app.include_router(api.router)
    app.include_router(pages.router)
    return app
