"""The recorder's event database, read-only, through the recorder's own query code: the capture catalog,
one capture, the events of its trace. A connection a call (SQLite read-only, WAL: never blocks the writer)."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fgc_common.registry import EventType
from recorder import query
from recorder.catalog import Capture

from .captures import CaptureFilters
from .trace import build_trace

T = EventType
AROUND_TYPES = [T.MOTOR_EVENT, T.SCHEDULER_STATE, T.MOTOR_TELEMETRY]
AROUND_LIMIT = 20_000


class StoreUnavailable(Exception):
    """No event database yet, or it cannot be read."""


class StoreReader:
    def __init__(self, db_path: Path):
        self.db_path = db_path

    @contextmanager
    def conn(self) -> Iterator[sqlite3.Connection]:
        try:
            c = query.connect(self.db_path)  # mode=ro: opening it can never create or change it
        except query.QueryError as exc:
            raise StoreUnavailable(str(exc)) from None
        try:
            yield c
        except sqlite3.Error as exc:
            raise StoreUnavailable(f"{self.db_path}: {exc}") from None
        finally:
            c.close()

    def readable(self) -> tuple[bool, str]:
        try:
            with self.conn() as c:
                c.execute("SELECT count(*) FROM meta").fetchone()
            return True, "ok"
        except StoreUnavailable as exc:
            return False, str(exc)

    def page(self, f: CaptureFilters, offset: int, limit: int) -> query.CapturePage:
        with self.conn() as c:
            return query.capture_page(
                c,
                since_ms=f.since_ms,
                until_ms=f.until_ms,
                label=f.camera,
                grid_index=f.grid_index,
                yaw_deg=f.yaw,
                pitch_deg=f.pitch,
                tolerance_deg=f.tolerance,
                offset=offset,
                limit=limit,
            )

    def capture(self, capture_id: str) -> Capture | None:
        with self.conn() as c:
            found = query.captures(c, capture_id=capture_id, limit=1)
        return found[0] if found else None

    def stored_event(self, capture_id: str, label: str) -> dict[str, Any] | None:
        """The data of the last stored event of this capture and camera (a re-encode replaces the first)."""
        with self.conn() as c:
            events = query.events(c, capture_id=capture_id, types=[T.IMAGE_STORED])
        found = [e.data for e in events if e.data.get("label") == label]
        return found[-1] if found else None

    def recent(self, types: list[str], limit: int) -> list[query.StoredEvent]:
        """The newest `limit` events of these types, oldest first (to seed the read model)."""
        with self.conn() as c:
            return list(reversed(query.events(c, types=types, limit=limit, newest_first=True)))

    def gaps(self, limit: int) -> list[dict[str, Any]]:
        with self.conn() as c:
            return query.gaps(c, limit=limit)

    def trace(self, capture_id: str) -> dict[str, Any] | None:
        with self.conn() as c:
            events = query.events(c, capture_id=capture_id)
            if not events:
                return None
            trigger = next((e for e in events if e.type == T.CAMERA_TRIGGER), None)
            move = query.move_before(c, trigger) if trigger is not None else None
            around: list[query.StoredEvent] = []
            if move is not None and trigger is not None:
                around = query.events(
                    c, types=AROUND_TYPES, since_ms=move.time_ms, until_ms=trigger.time_ms + 1, limit=AROUND_LIMIT
                )
        return build_trace(capture_id, events, move, around)
