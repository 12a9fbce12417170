"""The SQLite event database: its schema and the writer's transactions (the recorder is the only writer)."""

from __future__ import annotations

import logging
import sqlite3
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .classify import EventRow, RejectedRow
from .gaps import Gap

log = logging.getLogger("fgc.recorder.store")

SCHEMA_VERSION = "1"

DDL = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS events (
    pos         INTEGER PRIMARY KEY,          -- arrival order in this store
    id          TEXT NOT NULL UNIQUE,         -- the envelope id: a redelivery or replay is dropped
    type        TEXT NOT NULL,
    source      TEXT NOT NULL,
    sequence    INTEGER NOT NULL,
    time        TEXT NOT NULL,                -- envelope time, RFC 3339
    time_ms     INTEGER NOT NULL,             -- the same as unix ms, for range queries
    received_ms INTEGER NOT NULL,             -- when the recorder received it (unix ms)
    topic       TEXT NOT NULL,
    retained    INTEGER NOT NULL,
    capture_id  TEXT,                         -- data.capture_id when the event has one
    payload     BLOB NOT NULL                 -- the bytes exactly as received
);
CREATE INDEX IF NOT EXISTS events_type_time ON events (type, time_ms);
CREATE INDEX IF NOT EXISTS events_source_sequence ON events (source, sequence);
CREATE INDEX IF NOT EXISTS events_time ON events (time_ms);
CREATE INDEX IF NOT EXISTS events_capture ON events (capture_id) WHERE capture_id IS NOT NULL;
CREATE TABLE IF NOT EXISTS rejected (
    pos         INTEGER PRIMARY KEY,
    digest      TEXT NOT NULL UNIQUE,         -- sha256(topic NUL payload): the same bad message is one row
    first_ms    INTEGER NOT NULL,
    last_ms     INTEGER NOT NULL,
    count       INTEGER NOT NULL,             -- times received (a redelivery after a crash counts again)
    topic       TEXT NOT NULL,
    retained    INTEGER NOT NULL,
    code        TEXT NOT NULL,                -- the fgc.error code a consumer reports for it
    reason      TEXT NOT NULL,
    payload     BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS gaps (
    pos         INTEGER PRIMARY KEY,
    source      TEXT NOT NULL,
    expected    INTEGER NOT NULL,
    received    INTEGER NOT NULL,
    missing     INTEGER NOT NULL,
    detected_ms INTEGER NOT NULL
);
CREATE INDEX IF NOT EXISTS gaps_source ON gaps (source, detected_ms);
CREATE TABLE IF NOT EXISTS sources (          -- the gap tracker's state, so a restart resumes it
    source      TEXT PRIMARY KEY,
    last        INTEGER NOT NULL
);
"""


class StoreError(Exception):
    pass


class EventStore:
    """Owns the single read-write connection; used from the recorder's writer thread only."""

    def __init__(self, path: str | Path, synchronous: str = "FULL"):
        self.path = Path(path)
        self.synchronous = synchronous
        self.conn: sqlite3.Connection | None = None

    def open(self) -> None:
        try:
            self._open()
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open the event database: {exc}") from None

    def _open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # check_same_thread off: opened in start(), used by the writer thread only from then on
        conn = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False, timeout=30)
        # WAL: readers (dashboard, CLI) never block the writer and see only committed batches.
        if conn.execute("PRAGMA journal_mode=WAL").fetchone()[0].lower() != "wal":
            raise StoreError(f"{self.path}: cannot switch to WAL mode")
        # We ack a message to the broker only after its batch commits. In WAL mode NORMAL makes a commit
        # survive a process crash (the WAL write is in the OS cache) but not a power cut; FULL fsyncs the
        # WAL on every commit so an acked event survives a power cut too, the case on a field rig.
        # Group commit keeps the fsync cost per batch, not per event.
        conn.execute(f"PRAGMA synchronous={self.synchronous}")
        conn.execute("PRAGMA foreign_keys=OFF")
        conn.executescript(DDL)
        found = conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        if found is None:
            conn.execute("INSERT INTO meta (key, value) VALUES ('schema_version', ?)", (SCHEMA_VERSION,))
        elif found[0] != SCHEMA_VERSION:
            raise StoreError(f"{self.path}: schema version {found[0]}, this recorder writes {SCHEMA_VERSION}")
        self.conn = conn

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def _c(self) -> sqlite3.Connection:
        if self.conn is None:
            raise StoreError("store not open")
        return self.conn

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        conn = self._c()
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            if conn.in_transaction:  # SQLite already rolled back on some errors (SQLITE_FULL, I/O)
                conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    # ---- inside a transaction ------------------------------------------------------------------
    def insert_events(self, rows: Iterable[EventRow]) -> list[EventRow]:
        """INSERT OR IGNORE by id; returns the rows that were new."""
        conn = self._c()
        new: list[EventRow] = []
        for r in rows:
            cur = conn.execute(
                "INSERT OR IGNORE INTO events (id, type, source, sequence, time, time_ms, received_ms, topic, "
                "retained, capture_id, payload) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (
                    r.id,
                    r.type,
                    r.source,
                    r.sequence,
                    r.time,
                    r.time_ms,
                    r.received_ms,
                    r.topic,
                    int(r.retained),
                    r.capture_id,
                    r.payload,
                ),
            )
            if cur.rowcount == 1:
                new.append(r)
        return new

    def insert_rejected(self, rows: Iterable[RejectedRow]) -> list[RejectedRow]:
        """Returns the rows that were new (not seen before with the same topic and payload)."""
        conn = self._c()
        new: list[RejectedRow] = []
        for r in rows:
            cur = conn.execute(
                "INSERT OR IGNORE INTO rejected (digest, first_ms, last_ms, count, topic, retained, code, reason, "
                "payload) VALUES (?,?,?,1,?,?,?,?,?)",
                (r.digest, r.received_ms, r.received_ms, r.topic, int(r.retained), r.code, r.reason, r.payload),
            )
            if cur.rowcount == 1:
                new.append(r)
            else:
                conn.execute(
                    "UPDATE rejected SET count = count + 1, last_ms = ? WHERE digest = ?", (r.received_ms, r.digest)
                )
        return new

    def insert_gaps(self, gaps: Iterable[Gap]) -> None:
        self._c().executemany(
            "INSERT INTO gaps (source, expected, received, missing, detected_ms) VALUES (?,?,?,?,?)",
            [(g.source, g.expected, g.received, g.missing, g.detected_ms) for g in gaps],
        )

    def save_sources(self, last: dict[str, int]) -> None:
        self._c().executemany("INSERT OR REPLACE INTO sources (source, last) VALUES (?, ?)", list(last.items()))

    # ---- at start -------------------------------------------------------------------------------
    def load_sources(self) -> dict[str, int]:
        return dict(self._c().execute("SELECT source, last FROM sources").fetchall())

    def count(self, table: str = "events") -> int:
        if table not in ("events", "rejected", "gaps"):
            raise ValueError(table)
        return self._c().execute(f"SELECT count(*) FROM {table}").fetchone()[0]
