"""The uplink's two SQLite files: the recorder's event store (read-only, WAL) and its own state.

The recorder is the only writer of the event store; the uplink opens it with mode=ro (WAL: reading
never blocks the recorder's commits, and sees only whole batches) and ATTACHes it to its own state
database, so "what is catalogued and not yet confirmed" is one query. The state database holds each
object the site confirmed (or that will not be retried) and its fgc.uplink.uploaded.v1 envelope,
written before the event is published (durable first, announce second: the outbox shape), so a crash
between the two re-announces it with the same id.
"""

from __future__ import annotations

import functools
import json
import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import quote

from fgc_common.registry import EventType
from fgc_common.site_registry import BULK_TYPES, LANE_TELEMETRY

from .core import Image, StoreRow

F = TypeVar("F", bound=Callable[..., Any])


def _locked(fn: F) -> F:
    """One connection, three threads (events, images, state): one call at a time."""

    @functools.wraps(fn)
    def wrapper(self: Stores, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            return fn(self, *args, **kwargs)

    return wrapper  # type: ignore[return-value]


STATE_DDL = """
CREATE TABLE IF NOT EXISTS objects (
    stored_event_id TEXT NOT NULL,
    part            TEXT NOT NULL,                 -- thumb | jxl | sidecar
    key             TEXT NOT NULL,
    bytes           INTEGER NOT NULL,
    sha256          TEXT,
    state           TEXT NOT NULL,                 -- done | conflict | bad_digest | missing
    at_ms           INTEGER NOT NULL,
    envelope        TEXT,                          -- the fgc.uplink.uploaded.v1 envelope (done only)
    published       INTEGER NOT NULL DEFAULT 0,    -- 1 once the broker acknowledged it
    PRIMARY KEY (stored_event_id, part)
);
CREATE TABLE IF NOT EXISTS unsent (
    stored_event_id TEXT PRIMARY KEY,
    envelope        TEXT NOT NULL,
    published       INTEGER NOT NULL DEFAULT 0
);
"""

_BULK = tuple(sorted(BULK_TYPES))
_IN_BULK = "type IN (" + ",".join("?" * len(_BULK)) + ")"


def _lane_clause(lane: str) -> tuple[str, tuple[str, ...]]:
    return (_IN_BULK if lane == LANE_TELEMETRY else "NOT " + _IN_BULK), _BULK


# which objects an image still lacks (settled = any state in objects): any of its objects; its
# thumbnail (the newest-first pass); its .jxl or sidecar (the oldest-first backlog pass). Each pass
# reads only images it has work for: with one list for both, a backlog past two lookaheads stalled
# (the newest had their thumbnails and waited for the backlog pass, the oldest the other way round)
MISSING = {
    "any": "AND (SELECT count(*) FROM objects o WHERE o.stored_event_id = f.event_id) < "
    "(CASE WHEN thumbed THEN 3 ELSE 2 END) ",
    "thumb": "AND thumbed AND NOT EXISTS "
    "(SELECT 1 FROM objects o WHERE o.stored_event_id = f.event_id AND o.part = 'thumb') ",
    "body": "AND (SELECT count(*) FROM objects o WHERE o.stored_event_id = f.event_id "
    "AND o.part IN ('jxl', 'sidecar')) < 2 ",
}


class Stores:
    def __init__(self, store_path: str | Path, state_path: str | Path):
        self.store_path = Path(store_path)
        self.state_path = Path(state_path)
        self.conn: sqlite3.Connection | None = None
        self._lock = threading.RLock()

    def open(self) -> None:
        self.state_path.parent.mkdir(parents=True, exist_ok=True)
        conn = sqlite3.connect(self.state_path, isolation_level=None, check_same_thread=False, uri=False)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")  # an object recorded as done survives a power cut
        conn.executescript(STATE_DDL)
        self.conn = conn
        self._attach()

    def _attach(self) -> None:
        """The recorder's store, read-only (it may not exist yet on a rig's first start)."""
        c = self._c()
        if c.execute("SELECT 1 FROM pragma_database_list WHERE name='store'").fetchone():
            return
        if not self.store_path.is_file():
            return
        uri = f"file:{quote(str(self.store_path.resolve()))}?mode=ro"
        c.execute("ATTACH DATABASE ? AS store", (uri,))

    @_locked
    def has_store(self) -> bool:
        self._attach()
        c = self._c()
        row = c.execute("SELECT 1 FROM pragma_database_list WHERE name='store'").fetchone()
        if row is None:
            return False
        return c.execute("SELECT 1 FROM store.sqlite_master WHERE name='events'").fetchone() is not None

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def _c(self) -> sqlite3.Connection:
        if self.conn is None:
            raise RuntimeError("stores not open")
        return self.conn

    # ---- the event outbox -------------------------------------------------------------------------
    @_locked
    def batch(self, lane: str, after: int, limit: int, max_bytes: int) -> list[StoreRow]:
        clause, args = _lane_clause(lane)
        out: list[StoreRow] = []
        size = 0
        for r in self._c().execute(
            f"SELECT pos, id, type, source, sequence, time, payload FROM store.events "
            f"WHERE pos > ? AND {clause} ORDER BY pos LIMIT ?",
            (after, *args, limit),
        ):
            row = StoreRow(r[0], r[1], r[2], r[3], r[4], r[5], bytes(r[6]))
            size += len(row.payload)
            if out and size > max_bytes:
                break
            out.append(row)
        return out

    @_locked
    def pending(self, lane: str, after: int) -> bool:
        clause, args = _lane_clause(lane)
        q = f"SELECT 1 FROM store.events WHERE pos > ? AND {clause} LIMIT 1"
        return self._c().execute(q, (after, *args)).fetchone() is not None

    @_locked
    def lag(self, lane: str, after: int) -> tuple[int, int | None]:
        """(how many events of the lane are past the cursor, the time_ms of the oldest of them)."""
        clause, args = _lane_clause(lane)
        n, oldest = (
            self._c()
            .execute(f"SELECT count(*), min(time_ms) FROM store.events WHERE pos > ? AND {clause}", (after, *args))
            .fetchone()
        )
        return int(n), oldest

    @_locked
    def all_ids(self) -> dict[str, int]:
        """id -> pos of every event in the store (the fleet tests compare them with the site's)."""
        return dict(self._c().execute("SELECT id, pos FROM store.events").fetchall())

    # ---- images -----------------------------------------------------------------------------------
    _IMAGES = (
        "SELECT f.event_id, f.path, f.label, f.capture_id, f.unix_ms, f.bytes, f.sha256, "
        "coalesce(json_extract(e.payload, '$.data.thumbnail_path'), '') <> '' AS thumbed "
        "FROM store.files f LEFT JOIN store.events e ON e.id = f.event_id WHERE f.state = 'present' "
    )

    @_locked
    def images(self, newest_first: bool, limit: int, missing: str = "any") -> list[Image]:
        """Catalogued images on disk with an object not yet settled (`missing`: of which kind), by capture time."""
        order = "DESC" if newest_first else "ASC"
        q = self._IMAGES + MISSING[missing] + f"ORDER BY f.unix_ms {order}, f.path {order} LIMIT ?"
        rows = self._c().execute(q, (limit,))
        return [Image(r[0], r[1], r[2], r[3], r[4], r[5], r[6], bool(r[7])) for r in rows]

    @_locked
    def settled(self, stored_event_ids: list[str]) -> set[tuple[str, str]]:
        if not stored_event_ids:
            return set()
        marks = ",".join("?" * len(stored_event_ids))
        rows = self._c().execute(
            f"SELECT stored_event_id, part FROM objects WHERE stored_event_id IN ({marks})", stored_event_ids
        )
        return {(a, b) for a, b in rows}

    @_locked
    def image_lag(self) -> tuple[int, int, int | None]:
        """(images with an object not confirmed, their unconfirmed bytes (approx.: the .jxl), oldest unix_ms)."""
        row = (
            self._c()
            .execute(
                "SELECT count(*), coalesce(sum(f.bytes), 0), min(f.unix_ms) FROM store.files f "
                "WHERE f.state = 'present' AND NOT EXISTS "
                "(SELECT 1 FROM objects o WHERE o.stored_event_id = f.event_id AND o.part = 'jxl' AND o.state = 'done')"
            )
            .fetchone()
        )
        return int(row[0]), int(row[1]), row[2]

    @_locked
    def record(self, image: Image, part: str, key: str, size: int, sha256: str | None, state: str,
               envelope: dict[str, Any] | None) -> None:  # fmt: skip
        self._c().execute(
            "INSERT OR REPLACE INTO objects (stored_event_id, part, key, bytes, sha256, state, at_ms, envelope, "
            "published) VALUES (?,?,?,?,?,?,?,?,0)",
            (image.stored_event_id, part, key, size, sha256, state, int(time.time() * 1000),
             json.dumps(envelope) if envelope else None),
        )  # fmt: skip

    @_locked
    def unannounced(self) -> list[tuple[str, str, str, dict[str, Any]]]:
        """(table, stored_event_id, part, envelope) of every event recorded but not yet acknowledged."""
        c = self._c()
        out = [
            ("objects", sid, part, json.loads(env))
            for sid, part, env in c.execute(
                "SELECT stored_event_id, part, envelope FROM objects WHERE state = 'done' AND published = 0"
            ).fetchall()
        ]
        out += [
            ("unsent", sid, "", json.loads(env))
            for sid, env in c.execute("SELECT stored_event_id, envelope FROM unsent WHERE published = 0").fetchall()
        ]
        return out

    @_locked
    def announced(self, table: str, stored_event_id: str, part: str) -> None:
        if table == "objects":
            self._c().execute(
                "UPDATE objects SET published = 1 WHERE stored_event_id = ? AND part = ?", (stored_event_id, part)
            )
        else:
            self._c().execute("UPDATE unsent SET published = 1 WHERE stored_event_id = ?", (stored_event_id,))

    # ---- what retention deleted before the site had it ------------------------------------------
    @_locked
    def deleted_unsent(self, limit: int = 100) -> list[tuple[Image, str, str, list[str]]]:
        """(image, retention reason, retention event id, parts never confirmed) of images retention
        deleted with an object not confirmed, not yet reported."""
        rows = (
            self._c()
            .execute(
                "SELECT f.event_id, f.path, f.label, f.capture_id, f.unix_ms, f.bytes, f.sha256, "
                "coalesce(json_extract(e.payload, '$.data.thumbnail_path'), '') <> '', coalesce(f.reason, ''), "
                "coalesce((SELECT d.id FROM store.events d WHERE d.capture_id = f.capture_id AND d.type = ? "
                "  AND json_extract(d.payload, '$.data.stored_event_id') = f.event_id LIMIT 1), '') "
                "FROM store.files f LEFT JOIN store.events e ON e.id = f.event_id "
                "WHERE f.state IN ('deleting', 'deleted') "
                "AND NOT EXISTS (SELECT 1 FROM unsent u WHERE u.stored_event_id = f.event_id) LIMIT ?",
                (str(EventType.RETENTION_DELETED), limit * 4),
            )
            .fetchall()
        )
        out = []
        for r in rows:
            img = Image(r[0], r[1], r[2], r[3], r[4], r[5], r[6], bool(r[7]))
            have = {p for _, p in self.settled([img.stored_event_id])}
            missing = [p for p in img.parts() if p not in have]
            if missing:
                out.append((img, r[8], r[9], missing))
            else:  # every object at the site: nothing to report, remember that it was looked at
                self._c().execute(
                    "INSERT OR IGNORE INTO unsent (stored_event_id, envelope, published) VALUES (?, '{}', 1)",
                    (img.stored_event_id,),
                )
            if len(out) >= limit:
                break
        return out

    @_locked
    def record_unsent(self, stored_event_id: str, envelope: dict[str, Any]) -> None:
        self._c().execute(
            "INSERT OR IGNORE INTO unsent (stored_event_id, envelope, published) VALUES (?, ?, 0)",
            (stored_event_id, json.dumps(envelope)),
        )
