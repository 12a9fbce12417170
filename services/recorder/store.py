"""The SQLite event database: its schema and the writer's transactions (the recorder is the only writer)."""

from __future__ import annotations

import hashlib
import json
import logging
import posixpath
import sqlite3
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import astuple, dataclass
from pathlib import Path
from typing import Any

from fgc_common.registry import EventType

from .classify import EventRow, RejectedRow
from .gaps import Gap

log = logging.getLogger("fgc.recorder.store")

WAL_AUTOCHECKPOINT_PAGES = 1000  # SQLite's default, written down: ~4 MiB of WAL between checkpoints
WAL_MAX_BYTES = 8 * 1024 * 1024  # default of [recorder] wal_max_bytes (journal_size_limit)
CHECKPOINT_WAIT_MS = 200  # how long checkpoint() waits for readers before it tries again at the next check
REJECTED_PREFIX_BYTES = 1024  # default of [recorder] rejected_prefix_bytes
# what a rejected row costs against [recorder.retention] rejected_max_bytes: its variable columns plus
# the fixed ones (two hex digests, the numbers, the digest's index entry)
REJECTED_ROW_BYTES = 256
REJECTED_COST = f"length(payload) + length(CAST(reason AS BLOB)) + length(CAST(topic AS BLOB)) + {REJECTED_ROW_BYTES}"

SCHEMA_VERSION = "3"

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
    payload     BLOB NOT NULL,                -- the bytes exactly as received
    reconciled  INTEGER NOT NULL DEFAULT 0    -- 1: read from a sidecar in the output directory, not the bus
);
CREATE INDEX IF NOT EXISTS events_type_time ON events (type, time_ms);
CREATE INDEX IF NOT EXISTS events_source_sequence ON events (source, sequence);
CREATE INDEX IF NOT EXISTS events_time ON events (time_ms);
CREATE INDEX IF NOT EXISTS events_capture ON events (capture_id) WHERE capture_id IS NOT NULL;
-- the catalog's newest page: capture events in arrival order, newest first, read from the index alone
-- (created on open, so a database made before it gains it at the recorder's next start)
CREATE INDEX IF NOT EXISTS events_capture_order ON events (pos, type, capture_id, time_ms)
    WHERE capture_id IS NOT NULL;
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
    payload     BLOB NOT NULL,                -- the input's first rejected_prefix_bytes (v3; before: all of it)
    payload_bytes  INTEGER NOT NULL DEFAULT 0,    -- the whole input's length
    payload_sha256 TEXT NOT NULL DEFAULT ''       -- of the whole input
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

_FILES_DDL = """
CREATE TABLE IF NOT EXISTS files (            -- every stored image the catalog knows, and what retention did
    path        TEXT PRIMARY KEY,             -- <label>/<name>.jxl, relative to the output directory
    label       TEXT NOT NULL,
    capture_id  TEXT NOT NULL,
    unix_ms     INTEGER NOT NULL,
    bytes       INTEGER NOT NULL,
    sha256      TEXT,                         -- of the .jxl, from the CamEvent
    event_id    TEXT NOT NULL,                -- the CamEvent (fgc.image.stored.v1) id
    stored_ms   INTEGER NOT NULL,             -- when the recorder catalogued it
    state       TEXT NOT NULL DEFAULT 'present',  -- present | deleting | deleted | undeletable
    deleted_ms  INTEGER,                      -- when retention marked it (deleting, deleted, or failed)
    reason      TEXT                          -- max_age | min_free
);
CREATE INDEX IF NOT EXISTS files_state_time ON files (state, unix_ms);
-- retention forgets deleted files after deleted_files_keep_days (created on open, like events_capture_order)
CREATE INDEX IF NOT EXISTS files_deleted ON files (deleted_ms) WHERE state = 'deleted';
"""
DDL += _FILES_DDL


@dataclass(frozen=True)
class FileRow:
    path: str
    label: str
    capture_id: str
    unix_ms: int
    bytes: int
    sha256: str | None
    event_id: str


_INSERT_EVENT = (
    "INSERT OR IGNORE INTO events (id, type, source, sequence, time, time_ms, received_ms, topic, retained, "
    "capture_id, payload, reconciled) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)"
)


def _event_values(r: EventRow) -> tuple[Any, ...]:
    return (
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
        int(r.reconciled),
    )


# a FileRow's fields in order, then when it was stored
_INSERT_FILE = (
    "INSERT OR IGNORE INTO files (path, label, capture_id, unix_ms, bytes, sha256, event_id, stored_ms) "
    "VALUES (?,?,?,?,?,?,?,?)"
)


def file_row(ev: EventRow) -> FileRow | None:
    """The catalog's file entry for a stored-image event (None for every other type)."""
    if ev.type != EventType.IMAGE_STORED:
        return None
    data = ev.parsed_data if ev.parsed_data is not None else json.loads(ev.payload)["data"]
    return file_row_of(data, ev.id)


def file_row_of(data: dict[str, Any], event_id: str) -> FileRow:
    """The file entry of a stored-image event's data: `<label>/<file name>` under the output directory."""
    name = posixpath.basename(str(data["path"]).replace("\\", "/"))
    return FileRow(
        f"{data['label']}/{name}",
        data["label"],
        data["capture_id"],
        data["unix_ms"],
        data["bytes"],
        data.get("sha256"),
        event_id,
    )


def _as_bytes(rows: list[tuple[int, Any]]) -> list[tuple[int, bytes]]:
    return [(pos, p.encode() if isinstance(p, str) else bytes(p)) for pos, p in rows]


class StoreError(Exception):
    pass


class EventStore:
    """Owns the single read-write connection; used from the recorder's writer thread only."""

    def __init__(
        self,
        path: str | Path,
        synchronous: str = "FULL",
        busy_timeout_s: float = 30.0,
        rejected_prefix_bytes: int = REJECTED_PREFIX_BYTES,
        wal_max_bytes: int = WAL_MAX_BYTES,
    ):
        self.path = Path(path)
        self.synchronous = synchronous
        self.busy_timeout_s = busy_timeout_s
        self.rejected_prefix_bytes = rejected_prefix_bytes
        self.wal_max_bytes = wal_max_bytes
        self.conn: sqlite3.Connection | None = None
        self._rejected_bytes: int | None = None  # the rejected table's bytes (REJECTED_COST); None: count again

    def open(self) -> None:
        try:
            self._open()
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open the event database: {exc}") from None

    def _open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # check_same_thread off: opened in start(), used by the writer thread only from then on
        conn = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False, timeout=self.busy_timeout_s)
        # WAL: readers (dashboard, CLI) never block the writer and see only committed batches.
        if conn.execute("PRAGMA journal_mode=WAL").fetchone()[0].lower() != "wal":
            raise StoreError(f"{self.path}: cannot switch to WAL mode")
        # We ack a message to the broker only after its batch commits. In WAL mode NORMAL makes a commit
        # survive a process crash (the WAL write is in the OS cache) but not a power cut; FULL fsyncs the
        # WAL on every commit so an acked event survives a power cut too, the case on a field rig.
        # Group commit keeps the fsync cost per batch, not per event.
        conn.execute(f"PRAGMA synchronous={self.synchronous}")
        conn.execute("PRAGMA foreign_keys=OFF")
        conn.execute(f"PRAGMA busy_timeout={int(self.busy_timeout_s * 1000)}")
        # The WAL is checkpointed into the file every WAL_AUTOCHECKPOINT_PAGES (for a small wal_max_bytes,
        # every half of it) by the committing writer (PASSIVE: it never waits for a reader) and then reused
        # from its start, so it stays near that size -- unless readers keep the checkpoint from reaching
        # its end: then it grows, and without a limit SQLite never gives that space back.
        # journal_size_limit cuts it back to wal_max_bytes after the next checkpoint that resets it;
        # checkpoint() forces one (docs/recorder.md).
        page = conn.execute("PRAGMA page_size").fetchone()[0]
        every = max(100, min(WAL_AUTOCHECKPOINT_PAGES, self.wal_max_bytes // page // 2))  # well under the limit
        conn.execute(f"PRAGMA wal_autocheckpoint={every}")
        conn.execute(f"PRAGMA journal_size_limit={int(self.wal_max_bytes)}")
        fresh = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] == 0
        if fresh:
            # pages freed by retention go back to the OS a few at a time (PRAGMA incremental_vacuum);
            # it only takes effect before the first table exists (an older file reuses freed pages instead)
            conn.execute("PRAGMA auto_vacuum=INCREMENTAL")
        has_events = conn.execute("SELECT 1 FROM sqlite_master WHERE name='events'").fetchone() is not None
        found = None
        if has_events:
            found = conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        version = found[0] if found is not None else SCHEMA_VERSION
        if version not in ("1", "2", SCHEMA_VERSION):
            raise StoreError(f"{self.path}: schema version {version}, this recorder writes {SCHEMA_VERSION}")
        if version == "1":
            self._migrate_v1(conn)
        if version in ("1", "2"):
            self._migrate_v2(conn, self.rejected_prefix_bytes)
        conn.executescript(DDL)
        conn.execute("INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', ?)", (SCHEMA_VERSION,))
        self.conn = conn
        self._rejected_bytes = None

    @staticmethod
    def _migrate_v1(conn: sqlite3.Connection) -> None:
        """v1 -> v2: the reconciled flag and the files table, filled from the stored-image events."""
        log.info("migrating the event database from schema version 1 to 2")
        conn.execute("BEGIN IMMEDIATE")
        conn.execute("ALTER TABLE events ADD COLUMN reconciled INTEGER NOT NULL DEFAULT 0")
        for statement in filter(str.strip, _FILES_DDL.split(";")):  # executescript would commit first
            conn.execute(statement)
        rows = conn.execute(
            "SELECT id, payload, received_ms FROM events WHERE type = ?", (str(EventType.IMAGE_STORED),)
        ).fetchall()
        for event_id, payload, received_ms in rows:
            row = file_row_of(json.loads(payload)["data"], event_id)
            conn.execute(_INSERT_FILE, (*astuple(row), received_ms))
        conn.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
        conn.execute("COMMIT")

    @staticmethod
    def _migrate_v2(conn: sqlite3.Connection, prefix_bytes: int) -> None:
        """v2 -> v3: a rejected message is kept as a prefix, its length and its sha256, not whole."""
        log.info("migrating the event database from schema version 2 to 3")
        conn.execute("BEGIN IMMEDIATE")
        have = {r[1] for r in conn.execute("PRAGMA table_info(rejected)")}
        added = (("payload_bytes", "INTEGER NOT NULL DEFAULT 0"), ("payload_sha256", "TEXT NOT NULL DEFAULT ''"))
        for column, decl in added:
            if column not in have:
                conn.execute(f"ALTER TABLE rejected ADD COLUMN {column} {decl}")
        rows = conn.execute("SELECT pos, payload FROM rejected WHERE payload_sha256 = ''").fetchall()
        conn.executemany(
            "UPDATE rejected SET payload = ?, payload_bytes = ?, payload_sha256 = ? WHERE pos = ?",
            [(bytes(p[:prefix_bytes]), len(p), hashlib.sha256(p).hexdigest(), pos) for pos, p in _as_bytes(rows)],
        )
        conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (SCHEMA_VERSION,))
        conn.execute("COMMIT")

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
            self._rejected_bytes = None  # what the transaction added to it is gone
            if conn.in_transaction:  # SQLite already rolled back on some errors (SQLITE_FULL, I/O)
                conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    # ---- inside a transaction ------------------------------------------------------------------
    def insert_events(self, rows: Iterable[EventRow]) -> list[EventRow]:
        """INSERT OR IGNORE by id, the whole batch in one executemany; returns the rows that were new.

        A new row gets a pos above every row stored before (rowid = max + 1), so when fewer rows went in
        than were given (duplicates: a redelivery, a replay) the new ones are those above the old end."""
        conn = self._c()
        rows = list(rows)
        if not rows:
            return []
        end = conn.execute("SELECT max(pos) FROM events").fetchone()[0] or 0
        before = conn.total_changes
        conn.executemany(_INSERT_EVENT, [_event_values(r) for r in rows])
        inserted = conn.total_changes - before
        if inserted == len(rows):
            new = rows
        else:
            ids = {i for (i,) in conn.execute("SELECT id FROM events WHERE pos > ?", (end,))}
            new = []
            for r in rows:
                if r.id in ids:  # the first of several copies in the batch is the one stored
                    ids.discard(r.id)
                    new.append(r)
        files = [(*astuple(f), r.received_ms) for r in new if (f := file_row(r)) is not None]
        if files:
            conn.executemany(_INSERT_FILE, files)
        return new

    def insert_rejected(self, rows: Iterable[RejectedRow]) -> list[RejectedRow]:
        """Returns the rows that were new (not seen before with the same topic and payload). A new one
        keeps the input's first rejected_prefix_bytes, its length and its sha256, never all of it."""
        conn = self._c()
        new: list[RejectedRow] = []
        for r in rows:
            prefix = bytes(r.payload[: self.rejected_prefix_bytes])
            cur = conn.execute(
                "INSERT OR IGNORE INTO rejected (digest, first_ms, last_ms, count, topic, retained, code, reason, "
                "payload, payload_bytes, payload_sha256) VALUES (?,?,?,1,?,?,?,?,?,?,?)",
                (
                    r.digest, r.received_ms, r.received_ms, r.topic, int(r.retained), r.code, r.reason,
                    prefix, len(r.payload), hashlib.sha256(r.payload).hexdigest(),
                ),
            )  # fmt: skip
            if cur.rowcount == 1:
                new.append(r)
                if self._rejected_bytes is not None:
                    self._rejected_bytes += len(prefix) + len(r.reason.encode()) + len(r.topic.encode())
                    self._rejected_bytes += REJECTED_ROW_BYTES
            else:
                conn.execute(
                    "UPDATE rejected SET count = count + 1, last_ms = ? WHERE digest = ?", (r.received_ms, r.digest)
                )
        return new

    def rejected_bytes(self) -> int:
        """What the rejected table holds, by REJECTED_COST (counted once, then kept up to date)."""
        if self._rejected_bytes is None:
            sql = f"SELECT coalesce(sum({REJECTED_COST}), 0) FROM rejected"
            self._rejected_bytes = self._c().execute(sql).fetchone()[0]
        return self._rejected_bytes

    def cap_rejected(self, max_bytes: int) -> int:
        """Inside a transaction: delete the oldest rejected rows until the table holds at most max_bytes.
        Returns how many went."""
        excess = self.rejected_bytes() - max_bytes
        if excess <= 0:
            return 0
        conn = self._c()
        last, freed, n = None, 0, 0
        for pos, cost in conn.execute(f"SELECT pos, {REJECTED_COST} FROM rejected ORDER BY pos"):
            last, freed, n = pos, freed + cost, n + 1
            if freed >= excess:
                break
        if last is None:
            return 0
        conn.execute("DELETE FROM rejected WHERE pos <= ?", (last,))
        self._rejected_bytes = None
        log.warning("rejected table over %d bytes: dropped its %d oldest rows (%d bytes)", max_bytes, n, freed)
        return n

    def insert_gaps(self, gaps: Iterable[Gap]) -> None:
        self._c().executemany(
            "INSERT INTO gaps (source, expected, received, missing, detected_ms) VALUES (?,?,?,?,?)",
            [(g.source, g.expected, g.received, g.missing, g.detected_ms) for g in gaps],
        )

    def save_sources(self, last: dict[str, int]) -> None:
        self._c().executemany("INSERT OR REPLACE INTO sources (source, last) VALUES (?, ?)", list(last.items()))

    def forget_sources(self, names: Iterable[str]) -> None:
        self._c().executemany("DELETE FROM sources WHERE source = ?", [(n,) for n in names])

    # ---- between batches (retention's cadence) ------------------------------------------------------
    def after_prune(self) -> None:
        """Give pages freed by a prune back to the OS, a bounded number a time (a no-op for a file made
        before auto_vacuum was set: it reuses them instead)."""
        self._c().execute("PRAGMA incremental_vacuum(2000)").fetchall()

    def wal_bytes(self) -> int:
        try:
            return self.path.with_name(self.path.name + "-wal").stat().st_size
        except FileNotFoundError:
            return 0

    def checkpoint(self) -> bool | None:
        """When the WAL has grown past wal_max_bytes (readers held back the automatic checkpoints):
        checkpoint all of it into the file and truncate it, waiting at most CHECKPOINT_WAIT_MS for
        readers to move on. None when nothing was needed, else whether it got through."""
        if self.wal_bytes() <= self.wal_max_bytes:
            return None
        conn = self._c()
        conn.execute(f"PRAGMA busy_timeout={CHECKPOINT_WAIT_MS}")
        try:
            busy, wal_pages, done = conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()
        finally:
            conn.execute(f"PRAGMA busy_timeout={int(self.busy_timeout_s * 1000)}")
        ok = not busy
        outcome = "truncated it" if ok else "waits for readers; tried again at the next check"
        level = logging.INFO if ok else logging.WARNING
        log.log(
            level, "WAL over %d bytes: checkpoint %s (%d of %d pages)", self.wal_max_bytes, outcome, done, wal_pages
        )
        return ok

    # ---- at start -------------------------------------------------------------------------------
    def load_sources(self) -> dict[str, int]:
        return dict(self._c().execute("SELECT source, last FROM sources").fetchall())

    def count(self, table: str = "events") -> int:
        if table not in ("events", "rejected", "gaps", "files"):
            raise ValueError(table)
        return self._c().execute(f"SELECT count(*) FROM {table}").fetchone()[0]
