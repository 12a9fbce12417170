"""The site dashboard's Jinja2 templates, with the rig dashboard's filters and shared partials, apart from
the app so that the routers and the app both import them without importing each other."""

from __future__ import annotations

from pathlib import Path

from fastapi.templating import Jinja2Templates

from dashboard.templating import PARTIALS, fmt_ms

HERE = Path(__file__).parent
templates = Jinja2Templates(directory=[HERE / "templates", PARTIALS])
templates.env.filters["ms"] = fmt_ms
