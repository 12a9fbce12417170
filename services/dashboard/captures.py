"""The captures list's filters and paging, the same on the rig's dashboard and the site's: the API's query
parameters, the page's filter form and the rows the shared table partial (partials/_captures.html) draws,
each checked or shaped once here. Each dashboard asks its own store for the page: the rig's SQLite
catalog, or the site's PostgreSQL across rigs (which adds a rig filter and a rig column of its own)."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Annotated, Any
from urllib.parse import urlencode

from fastapi import HTTPException, Query

from fgc_common import registry
from recorder import query

PAGE_SIZE = 20  # rows of the captures page
MAX_MS = 2**53  # any time a browser or SQLite can hold
MAX_OFFSET = 10_000_000
MAX_GRID_INDEX = 1_000_000
MAX_DEG = 1e6
LABEL = re.compile(registry.LABEL_PATTERN)
# what the page's own filter errors are (the store's being down is said apart)
FORM_ERRORS = (query.QueryError, ValueError, OverflowError)


def parse_ms(value: str | None) -> int | None:
    """query.parse_time, plus a range check (an absurd '-1e20d' would overflow SQLite's integers)."""
    try:
        ms = query.parse_time(value)
    except (OverflowError, ValueError) as exc:  # QueryError is a ValueError's sibling: caught below
        raise query.QueryError(f"not a time: {value!r} ({exc})") from None
    if ms is not None and not -MAX_MS <= ms <= MAX_MS:
        raise query.QueryError(f"time {value!r} out of range")
    return ms


@dataclass(frozen=True)
class CaptureFilters:
    since_ms: int | None = None
    until_ms: int | None = None
    camera: str | None = None
    grid_index: int | None = None
    yaw: float | None = None  # trigger yaw, compared modulo 360
    pitch: float | None = None
    tolerance: float = 0.5  # for yaw and pitch, degrees


@dataclass(frozen=True)
class Paging:
    offset: int
    limit: int

    def links(self, total: int) -> dict[str, int | None]:
        """The offsets of the pages before and after this one (None at either end)."""
        return {
            "next_offset": self.offset + self.limit if self.offset + self.limit < total else None,
            "prev_offset": max(0, self.offset - self.limit) if self.offset > 0 else None,
        }


def _time(value: str | None, name: str) -> int | None:
    try:
        return parse_ms(value)
    except query.QueryError as exc:
        raise HTTPException(422, f"{name}: {exc}") from None


def api_filters(
    since: Annotated[str | None, Query(max_length=64, description="unix ms, ISO 8601, or -10m / -2h / -1d")] = None,
    until: Annotated[str | None, Query(max_length=64, description="end of the range (exclusive), same forms")] = None,
    camera: Annotated[str | None, Query(pattern=registry.LABEL_PATTERN, description="camera label")] = None,
    grid_index: Annotated[int | None, Query(ge=0, le=MAX_GRID_INDEX, description="scan-grid waypoint")] = None,
    yaw: Annotated[
        float | None, Query(ge=-MAX_DEG, le=MAX_DEG, description="trigger yaw, degrees (modulo 360)")
    ] = None,
    pitch: Annotated[float | None, Query(ge=-MAX_DEG, le=MAX_DEG, description="trigger pitch, degrees")] = None,
    tolerance: Annotated[float, Query(ge=0, le=180, description="for yaw and pitch, degrees")] = 0.5,
) -> CaptureFilters:
    """/api/captures' filters (a FastAPI dependency); a time that does not parse is a 422 naming it."""
    return CaptureFilters(_time(since, "since"), _time(until, "until"), camera, grid_index, yaw, pitch, tolerance)


def api_paging(
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0, limit: Annotated[int, Query(ge=1, le=200)] = 20
) -> Paging:
    return Paging(offset, limit)


@dataclass(frozen=True)
class CaptureForm:
    """The captures page's filter form as typed: shown back in the form and kept in the pager's links; a
    bad value is the page's error message, not a 422 (the form stays on screen to be corrected)."""

    fields: dict[str, str]  # since, until, camera, grid_index, yaw, pitch (the site adds rig), in that order
    offset: int

    @property
    def qs(self) -> str:
        """The filters given, for the pager's links."""
        return urlencode({k: v for k, v in self.fields.items() if v})

    def filters(self) -> CaptureFilters:
        """The typed filters; a FORM_ERRORS exception names the bad field."""
        f = self.fields
        camera = f["camera"] or None
        if camera is not None and not LABEL.match(camera):
            raise ValueError(f"camera {camera!r} is not a camera label")
        return CaptureFilters(
            since_ms=parse_ms(f["since"] or None),
            until_ms=parse_ms(f["until"] or None),
            camera=camera,
            grid_index=_bounded(int, f["grid_index"], 0, MAX_GRID_INDEX, "grid index"),
            yaw=_bounded(float, f["yaw"], -MAX_DEG, MAX_DEG, "yaw"),
            pitch=_bounded(float, f["pitch"], -MAX_DEG, MAX_DEG, "pitch"),
        )


def _bounded(kind: Callable[[str], Any], text: str, lo: float, hi: float, name: str) -> Any:
    if not text:
        return None
    value = kind(text)  # ValueError names the bad text
    if not lo <= value <= hi:  # also false for NaN
        raise ValueError(f"{name} {text!r} outside [{lo:g}, {hi:g}]")
    return value


def page_form(since_default: str = "") -> Callable[..., CaptureForm]:
    """The captures page's form (a FastAPI dependency); since_default: the range shown before any filter."""

    def form(
        since: Annotated[str, Query(max_length=64)] = since_default,
        until: Annotated[str, Query(max_length=64)] = "",
        camera: Annotated[str, Query(max_length=32)] = "",
        grid_index: Annotated[str, Query(max_length=12)] = "",
        yaw: Annotated[str, Query(max_length=24)] = "",
        pitch: Annotated[str, Query(max_length=24)] = "",
        offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
    ) -> CaptureForm:
        fields = {"since": since, "until": until, "camera": camera, "grid_index": grid_index, "yaw": yaw}
        return CaptureForm({**fields, "pitch": pitch}, offset)

    return form


@dataclass(frozen=True)
class Row:
    """One capture as the table partial draws it. `path` is what names it in every link: its id on a rig,
    <rig>/<id> at the site (/captures/<path>, /trace/<path>, /api/captures/<path>/<label>/thumbnail)."""

    path: str
    capture_id: str
    trigger_ms: int | None
    yaw_deg: float | None
    pitch_deg: float | None
    grid_index: int | None
    thumbs: list[tuple[str, bool]]  # (camera label, has a thumbnail), by label
    rig: str | None = None  # the site's rig column
    complete: bool = True


@dataclass(frozen=True)
class Table:
    """One page of rows for partials/_captures.html: the summary line, the table, the pager."""

    rows: list[Row]
    total: int
    offset: int
    size: int
    qs: str

    @classmethod
    def of(cls, rows: Iterable[Row], total: int, form: CaptureForm, size: int = PAGE_SIZE) -> Table:
        return cls(list(rows), total, form.offset, size, form.qs)
