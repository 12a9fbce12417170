"""An event database written by the first recorder (schema version 1: no `reconciled` column, no files
table) opens in this one: the catalog's files are filled from its stored-image events, nothing else moves."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from recorder.store import DDL, SCHEMA_VERSION, EventStore

EXAMPLE = Path(__file__).parents[2] / "schemas" / "examples" / "fgc.image.stored.v1" / "valid-lossless.json"


def v1_database(path: Path, payload: bytes) -> None:
    # version 1: the same tables without the events' last column (`reconciled`) and without `files`
    lines = [line for line in DDL.splitlines() if not line.lstrip().startswith("reconciled ")]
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
