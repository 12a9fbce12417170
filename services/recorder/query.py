"""Read-only queries of the event database: events, gaps, rejected messages, the capture catalog.

Every connection is opened read-only (the recorder is the only writer); in WAL mode a reader sees the
last committed batch and never blocks the writer. Used by the CLI, replay, MCAP export and the dashboard.
"""

from __future__ import annotations

import heapq
import json
import logging
import re
import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from urllib.parse import quote

from fgc_common.clock import unix_ms
from fgc_common.registry import EventType

from .catalog import CAPTURE_TYPES, FRAME, STORED, TRIGGER, Capture, project
from .classify import EventRow

log = logging.getLogger("fgc.recorder.query")

MOTOR_CMD = str(EventType.MOTOR_CMD)


class QueryError(Exception):
    """A bad filter value or a database that cannot be opened; the message says which."""


@dataclass(frozen=True)
class StoredEvent(EventRow):
    """An event as the store holds it: the row the recorder wrote, plus its arrival position."""

    pos: int = 0

    @property
    def envelope(self) -> dict[str, Any]:
        return json.loads(self.payload)

    @property
    def data(self) -> dict[str, Any]:
        return self.envelope["data"]


_EVENT_COLS = "pos, id, type, source, sequence, time, time_ms, received_ms, topic, retained, capture_id, payload"


def _stored(row: tuple[Any, ...]) -> StoredEvent:
    """One row of `SELECT {_EVENT_COLS}` as a StoredEvent."""
    pos, eid, etype, source, seq, etime, time_ms, received_ms, topic, retained, cid, payload = row
    return StoredEvent(
        id=eid,
        type=etype,
        source=source,
        sequence=seq,
        time=etime,
        time_ms=time_ms,
        received_ms=received_ms,
        topic=topic,
        retained=bool(retained),
        capture_id=cid,
        payload=bytes(payload),
        pos=pos,
    )


def connect(db_path: str | Path) -> sqlite3.Connection:
    path = Path(db_path)
    if not path.is_file():
        raise QueryError(f"{path}: no event database (has the recorder run?)")
    try:
        conn = sqlite3.connect(f"file:{quote(str(path.resolve()))}?mode=ro", uri=True, check_same_thread=False)
        conn.execute("SELECT 1 FROM events LIMIT 1")
    except sqlite3.Error as exc:
        raise QueryError(f"{path}: cannot read the event database: {exc}") from None
    return conn


_RELATIVE = re.compile(r"^-(\d+(?:\.\d+)?)(ms|s|m|h|d)$")
_UNIT_MS = {"ms": 1, "s": 1000, "m": 60_000, "h": 3_600_000, "d": 86_400_000}


def parse_time(text: str | int | None, now_ms: int | None = None) -> int | None:
    """unix ms, RFC 3339 / ISO 8601 (naive means UTC), or relative to now: '-90s', '-10m', '-2h', '-1d'."""
    if text is None or text == "":
        return None
    if isinstance(text, int):
        return text
    text = text.strip()
    if text.isdigit():
        return int(text)
    m = _RELATIVE.match(text)
    if m:
        return (unix_ms() if now_ms is None else now_ms) - int(float(m.group(1)) * _UNIT_MS[m.group(2)])
    try:
        dt = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise QueryError(f"not a time: {text!r} (use unix ms, ISO 8601 or -10m/-2h/-1d)") from None
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return int(dt.timestamp() * 1000)


def _where(
    types: Sequence[str] | None,
    source: str | None,
    since_ms: int | None,
    until_ms: int | None,
    capture_id: str | None,
    after_pos: int | None,
) -> tuple[str, list[Any]]:
    clauses: list[str] = []
    args: list[Any] = []
    if types:
        clauses.append(f"type IN ({','.join('?' * len(types))})")
        args += list(types)
    if source:
        clauses.append("source = ?")
        args.append(source)
    if since_ms is not None:
        clauses.append("time_ms >= ?")
        args.append(since_ms)
    if until_ms is not None:
        clauses.append("time_ms < ?")
        args.append(until_ms)
    if capture_id:
        clauses.append("capture_id = ?")
        args.append(capture_id)
    if after_pos is not None:
        clauses.append("pos > ?")
        args.append(after_pos)
    return (" WHERE " + " AND ".join(clauses)) if clauses else "", args


def iter_events(
    conn: sqlite3.Connection,
    *,
    types: Sequence[str] | None = None,
    source: str | None = None,
    since_ms: int | None = None,
    until_ms: int | None = None,
    capture_id: str | None = None,
    after_pos: int | None = None,
    limit: int | None = None,
    newest_first: bool = False,
) -> Iterator[StoredEvent]:
    """Events matching every given filter, in arrival order (time range on the envelope time, [since, until))."""
    where, args = _where(types, source, since_ms, until_ms, capture_id, after_pos)
    sql = f"SELECT {_EVENT_COLS} FROM events{where} ORDER BY pos {'DESC' if newest_first else 'ASC'}"
    if limit is not None:
        sql += " LIMIT ?"
        args.append(int(limit))
    for row in conn.execute(sql, args):
        yield _stored(row)


def events(conn: sqlite3.Connection, **filters: Any) -> list[StoredEvent]:
    return list(iter_events(conn, **filters))


def count_events(
    conn: sqlite3.Connection,
    *,
    types: Sequence[str] | None = None,
    source: str | None = None,
    since_ms: int | None = None,
    until_ms: int | None = None,
    capture_id: str | None = None,
) -> int:
    where, args = _where(types, source, since_ms, until_ms, capture_id, None)
    return conn.execute(f"SELECT count(*) FROM events{where}", args).fetchone()[0]


def counts_by_type(conn: sqlite3.Connection) -> dict[str, int]:
    return dict(conn.execute("SELECT type, count(*) FROM events GROUP BY type ORDER BY type").fetchall())


def gaps(conn: sqlite3.Connection, source: str | None = None, limit: int | None = None) -> list[dict[str, Any]]:
    sql = "SELECT source, expected, received, missing, detected_ms FROM gaps"
    args: list[Any] = []
    if source:
        sql += " WHERE source = ?"
        args.append(source)
    sql += " ORDER BY pos DESC"
    if limit is not None:
        sql += " LIMIT ?"
        args.append(int(limit))
    keys = ("source", "expected", "received", "missing", "detected_ms")
    return [dict(zip(keys, r)) for r in conn.execute(sql, args)]


def rejected(conn: sqlite3.Connection, limit: int | None = None) -> list[dict[str, Any]]:
    """Newest first; `payload` is the input's first bytes, `payload_bytes` and `payload_sha256` its whole."""
    keys = ("first_ms", "last_ms", "count", "topic", "retained", "code", "reason", "payload", "payload_bytes",
            "payload_sha256")  # fmt: skip
    sql = f"SELECT {', '.join(keys)} FROM rejected ORDER BY pos DESC"
    args: list[Any] = []
    if limit is not None:
        sql += " LIMIT ?"
        args.append(int(limit))
    return [dict(zip(keys, r)) for r in conn.execute(sql, args)]


def captures(
    conn: sqlite3.Connection,
    *,
    since_ms: int | None = None,
    until_ms: int | None = None,
    capture_id: str | None = None,
    limit: int | None = None,
) -> list[Capture]:
    """The capture catalog, newest first: captures with any trigger/frame/stored event in the range.

    Newest = by the capture's first such event in the store (arrival order), so a capture whose
    trigger was not recorded is listed too. A page without a lower time bound is read from the newest
    capture events down (`_newest_ids`); with one, the range bounds the work and the plain grouping
    is used."""
    if limit is not None and since_ms is None and capture_id is None and _has_order_index(conn):
        ids = _newest_ids(conn, int(limit), 0, until_ms)
    else:
        ids = _grouped_ids(conn, since_ms, until_ms, capture_id, limit)
    return _load_captures(conn, ids)


_TYPES_IN = f"type IN ({','.join('?' * len(CAPTURE_TYPES))})"
_CAPTURE_TYPES = [str(t) for t in CAPTURE_TYPES]


def _grouped_ids(
    conn: sqlite3.Connection, since_ms: int | None, until_ms: int | None, capture_id: str | None, limit: int | None
) -> list[str]:
    """The catalog's definition: capture ids by their first capture event in the range, newest first."""
    where, args = _where(CAPTURE_TYPES, None, since_ms, until_ms, capture_id, None)
    where += " AND capture_id IS NOT NULL"
    sql = f"SELECT capture_id, min(pos) AS first FROM events{where} GROUP BY capture_id ORDER BY first DESC"
    if limit is not None:
        sql += " LIMIT ?"
        args.append(int(limit))
    return [r[0] for r in conn.execute(sql, args)]


def _has_order_index(conn: sqlite3.Connection) -> bool:
    """A database the recorder has not opened since the index came is read the plain way."""
    sql = "SELECT 1 FROM sqlite_master WHERE type = 'index' AND name = 'events_capture_order'"
    return conn.execute(sql).fetchone() is not None


def _newest_ids(conn: sqlite3.Connection, limit: int, offset: int, until_ms: int | None) -> list[str]:
    """The same ids as `_grouped_ids` (no lower time bound), reading only as far back as the page needs.

    Walks the capture events newest first on events_capture_order and looks up each new capture's
    first event (events_capture). Every capture not met yet lies wholly below the walk's position, so
    once offset + limit captures met begin at or above it, the page is settled."""
    need = offset + limit
    if need <= 0:
        return []
    bound, bound_args = ("", []) if until_ms is None else (" AND time_ms < ?", [until_ms])
    walk = (
        "SELECT pos, capture_id FROM events INDEXED BY events_capture_order "
        f"WHERE capture_id IS NOT NULL AND {_TYPES_IN}{bound} ORDER BY pos DESC"
    )
    first_of = (
        "SELECT min(pos) FROM events INDEXED BY events_capture "
        f"WHERE capture_id = ? AND capture_id IS NOT NULL AND {_TYPES_IN}{bound}"
    )
    first: dict[str, int] = {}
    above: list[int] = []  # firsts of captures met, not yet passed by the walk (a max-heap, negated)
    settled = 0
    for pos, cid in conn.execute(walk, [*_CAPTURE_TYPES, *bound_args]):
        if cid not in first:
            first[cid] = conn.execute(first_of, [cid, *_CAPTURE_TYPES, *bound_args]).fetchone()[0]
            heapq.heappush(above, -first[cid])
        while above and -above[0] >= pos:
            heapq.heappop(above)
            settled += 1
        if settled >= need:
            break
    return sorted(first, key=first.__getitem__, reverse=True)[offset:need]


def _load_captures(conn: sqlite3.Connection, ids: list[str]) -> list[Capture]:
    """The catalog entries of these capture ids, in the order given."""
    if not ids:
        return []
    found: list[list[Any]] = []
    for chunk in (ids[i : i + 500] for i in range(0, len(ids), 500)):  # stay under SQLite's variable limit
        # The partial events_capture index reads a few rows a capture (left to itself SQLite takes
        # events_type_time for the type list and filters every capture event in the store). SQLite cuts
        # `data` out of each validated payload and returns the page as one JSON array: one decode for
        # the page instead of one a row, the larger part of a page's time.
        sql = (
            "SELECT json_group_array(json_array(pos, type, id, json_extract(CAST(payload AS TEXT), '$.data'))) "
            f"FROM events INDEXED BY events_capture WHERE capture_id IN ({','.join('?' * len(chunk))}) "
            f"AND capture_id IS NOT NULL AND {_TYPES_IN}"
        )
        found += json.loads(conn.execute(sql, [*chunk, *_CAPTURE_TYPES]).fetchone()[0])
    found.sort(key=lambda r: r[0])  # arrival order
    rows = [(t, i, d) for _, t, i, d in found]
    catalog = project(rows)
    return [catalog[i] for i in ids if i in catalog]


@dataclass(frozen=True)
class CapturePage:
    captures: list[Capture]
    total: int  # captures matching the filters, on every page
    offset: int
    limit: int


_DATA = "json_extract(CAST(payload AS TEXT), '$.data.{}')"


def capture_page(
    conn: sqlite3.Connection,
    *,
    since_ms: int | None = None,
    until_ms: int | None = None,
    label: str | None = None,
    grid_index: int | None = None,
    yaw_deg: float | None = None,
    pitch_deg: float | None = None,
    tolerance_deg: float = 0.5,
    offset: int = 0,
    limit: int = 50,
) -> CapturePage:
    """One page of the catalog, newest first, filtered by time range, camera and position.

    label: a frame or stored image of that camera; grid_index: the trigger's scan-grid index; yaw/pitch:
    the trigger's (or, without one, a stored image's) encoder position within tolerance_deg (yaw
    compared modulo 360).
    """
    if offset < 0 or limit < 0:
        raise QueryError(f"offset and limit must not be negative (got {offset}, {limit})")
    where, args = _where(CAPTURE_TYPES, None, since_ms, until_ms, None, None)
    where += " AND capture_id IS NOT NULL"
    having: list[str] = []
    hargs: list[Any] = []
    trigger, frame, stored = str(TRIGGER), str(FRAME), str(STORED)  # a capture's events also hold its deletions
    if label is not None:
        having.append(f"max(type IN (?, ?) AND {_DATA.format('label')} = ?)")
        hargs += [frame, stored, label]
    if grid_index is not None:
        having.append(f"max(type = ? AND {_DATA.format('grid_index')} = ?)")
        hargs += [trigger, grid_index]
    if yaw_deg is not None:
        d = f"({_DATA.format('yaw_deg')} - ?)"
        having.append(f"max(type IN (?, ?) AND abs({d} - 360.0 * round({d} / 360.0)) <= ?)")
        hargs += [trigger, stored, yaw_deg, yaw_deg, tolerance_deg]
    if pitch_deg is not None:
        having.append(f"max(type IN (?, ?) AND abs({_DATA.format('pitch_deg')} - ?) <= ?)")
        hargs += [trigger, stored, pitch_deg, tolerance_deg]
    if not having and since_ms is None and _has_order_index(conn):  # the dashboard's plain newest pages
        bound, bound_args = ("", []) if until_ms is None else (" AND time_ms < ?", [until_ms])
        count = (
            "SELECT count(DISTINCT capture_id) FROM events INDEXED BY events_capture_order "
            f"WHERE capture_id IS NOT NULL AND {_TYPES_IN}{bound}"
        )
        total = conn.execute(count, [*_CAPTURE_TYPES, *bound_args]).fetchone()[0]
        return CapturePage(_load_captures(conn, _newest_ids(conn, limit, offset, until_ms)), total, offset, limit)
    sql = f"SELECT capture_id, min(pos) AS first FROM events{where} GROUP BY capture_id"
    if having:
        sql += " HAVING " + " AND ".join(having)
    base = [*args, *hargs]
    total = conn.execute(f"SELECT count(*) FROM ({sql})", base).fetchone()[0]
    ids = [r[0] for r in conn.execute(f"{sql} ORDER BY first DESC LIMIT ? OFFSET ?", [*base, limit, offset])]
    return CapturePage(_load_captures(conn, ids), total, offset, limit)


def move_before(conn: sqlite3.Connection, trigger: StoredEvent, window_ms: int = 120_000) -> StoredEvent | None:
    """The move command that led to a trigger: the scheduler's last `move` before it in its own sequence
    (one publisher, so its sequence orders the two; arrival order across topics would not), within
    window_ms before the trigger so that an earlier process life is not taken for it."""
    sql = (
        f"SELECT {_EVENT_COLS} FROM events WHERE type = ? AND source = ? AND sequence < ? "
        "AND time_ms BETWEEN ? AND ? ORDER BY sequence DESC LIMIT 50"
    )
    args = [MOTOR_CMD, trigger.source, trigger.sequence, trigger.time_ms - window_ms, trigger.time_ms]
    for row in conn.execute(sql, args):
        ev = _stored(row)
        if ev.data.get("action") == "move":
            return ev
    return None
