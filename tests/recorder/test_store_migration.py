"""An event database written by the first recorder (schema version 1: no `reconciled` column, no files
table) opens in this one: the catalog's files are filled from its stored-image events, nothing else moves."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from recorder.store import DDL, SCHEMA_VERSION, EventStore

EXAMPLE = Path(__file__).parents[2] / "schemas" / "examples" / "fgc.image.stored.v1" / "valid-lossless.json"


def v1_database(path: Path, payload: bytes) -> None:
    # version 1: the same tables without the events' last column (`reconciled`) and without `files`, and
    # `rejected` as in version 2
    ddl = DDL[: DDL.index("CREATE TABLE IF NOT EXISTS rejected")] + V2_REJECTED + ";\n"
    ddl += DDL[DDL.index("CREATE TABLE IF NOT EXISTS gaps") :]
    lines = [line for line in ddl.splitlines() if not line.lstrip().startswith("reconciled ")]
    ddl = "\n".join(lines).replace("payload     BLOB NOT NULL,", "payload     BLOB NOT NULL")
    assert "CREATE TABLE IF NOT EXISTS files" in ddl
    ddl = ddl[: ddl.index("CREATE TABLE IF NOT EXISTS files")]
    conn = sqlite3.connect(path)
    conn.executescript(ddl)
    assert "reconciled" not in [r[1] for r in conn.execute("PRAGMA table_info(events)")]
    conn.execute("INSERT INTO meta VALUES ('schema_version', '1')")
    env = json.loads(payload)
    conn.execute(
        "INSERT INTO events (id, type, source, sequence, time, time_ms, received_ms, topic, retained, capture_id,"
        " payload) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
        (
            env["id"],
            env["type"],
            env["source"],
            env["sequence"],
            env["time"],
            1,
            1234,
            "t",
            0,
            env["data"]["capture_id"],
            payload,
        ),
    )
    conn.commit()
    conn.close()


def test_a_version_1_database_gains_the_files_of_its_stored_images(tmp_path):
    payload = EXAMPLE.read_bytes()
    data = json.loads(payload)["data"]
    db = tmp_path / "events.db"
    v1_database(db, payload)
    store = EventStore(db)
    store.open()
    try:
        conn = store.conn
        assert conn is not None
        assert conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()[0] == SCHEMA_VERSION
        files = conn.execute("SELECT path, label, capture_id, bytes, event_id, stored_ms FROM files").fetchall()
        name = Path(data["path"]).name
        assert files == [
            (
                f"{data['label']}/{name}",
                data["label"],
                data["capture_id"],
                data["bytes"],
                json.loads(payload)["id"],
                1234,
            )
        ]
        assert conn.execute("SELECT reconciled FROM events").fetchall() == [(0,)]
    finally:
        store.close()


V2_REJECTED = """CREATE TABLE rejected (
    pos INTEGER PRIMARY KEY, digest TEXT NOT NULL UNIQUE, first_ms INTEGER NOT NULL, last_ms INTEGER NOT NULL,
    count INTEGER NOT NULL, topic TEXT NOT NULL, retained INTEGER NOT NULL, code TEXT NOT NULL,
    reason TEXT NOT NULL, payload BLOB NOT NULL
)"""


def v2_database(path: Path, payloads: list[bytes]) -> None:
    """Version 2: every table of today but `rejected` without payload_bytes / payload_sha256 (it kept the
    whole input) and no files_deleted index."""
    conn = sqlite3.connect(path)
    ddl = DDL[: DDL.index("CREATE TABLE IF NOT EXISTS rejected")] + DDL[DDL.index("CREATE TABLE IF NOT EXISTS gaps") :]
    ddl = "\n".join(line for line in ddl.splitlines() if "files_deleted" not in line)
    conn.executescript(ddl)
    conn.execute(V2_REJECTED)
    conn.execute("INSERT INTO meta VALUES ('schema_version', '2')")
    for i, p in enumerate(payloads):
        conn.execute(
            "INSERT INTO rejected (digest, first_ms, last_ms, count, topic, retained, code, reason, payload) "
            "VALUES (?, 1, 2, 3, 't', 0, 'input.malformed_json', 'not JSON', ?)",
            (f"d{i}", p),
        )
    conn.commit()
    conn.close()


def test_a_version_2_database_keeps_only_a_prefix_and_the_sha256_of_each_rejected_input(tmp_path):
    import hashlib

    payloads = [b"{" + b"x" * 50_000, b"{short"]
    db = tmp_path / "events.db"
    v2_database(db, payloads)
    store = EventStore(db, rejected_prefix_bytes=100)
    store.open()
    try:
        conn = store.conn
        assert conn is not None
        assert conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()[0] == SCHEMA_VERSION == "3"
        rows = conn.execute(
            "SELECT payload, payload_bytes, payload_sha256, count FROM rejected ORDER BY pos"
        ).fetchall()
        assert rows == [(p[:100], len(p), hashlib.sha256(p).hexdigest(), 3) for p in payloads]
        assert conn.execute("SELECT name FROM sqlite_master WHERE name = 'files_deleted'").fetchone() is not None
    finally:
        store.close()
    again = EventStore(db)  # opening a version-3 file again changes nothing
    again.open()
    try:
        assert again.conn is not None
        assert again.conn.execute("SELECT payload_bytes FROM rejected ORDER BY pos").fetchall() == [(50_001,), (6,)]
    finally:
        again.close()
