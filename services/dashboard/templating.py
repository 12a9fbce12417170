"""The pages' Jinja2 templates and filters, apart from the app so that the routers and the app both import
them without importing each other."""

from __future__ import annotations

from pathlib import Path

from fastapi.templating import Jinja2Templates

from fgc_common.clock import rfc3339_ms

HERE = Path(__file__).parent
PARTIALS = HERE / "partials"  # the pieces both dashboards' pages import (the site's loader searches here too)
templates = Jinja2Templates(directory=[HERE / "templates", PARTIALS])


def fmt_ms(ms: int | None) -> str:
    """unix ms as `YYYY-MM-DD HH:MM:SS.mmm UTC` ('' for None): the templates' `ms` filter."""
    return "" if ms is None else rfc3339_ms(int(ms)).replace("T", " ").replace("Z", " UTC")


templates.env.filters["ms"] = fmt_ms
