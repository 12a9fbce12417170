"""The catalog's indexed queries give exactly what its plain definition gives, on a real SQLite store with
captures missing their trigger, captures whose frames arrive first, interleaved captures, deletion-only
captures and other event types that carry a capture id."""

from __future__ import annotations

import json
import random
import sqlite3

import pytest

from recorder import query
from recorder.catalog import CAPTURE_TYPES, DELETED, FRAME, STORED, TRIGGER, project
from recorder.classify import EventRow
from recorder.store import EventStore

from .helpers import envelope, frame, stored, trigger

T0 = 1_800_000_000_000


def _row(event_type: str, data: dict, seq: int, time_ms: int) -> EventRow:
    env = envelope(str(event_type), data, seq, time_ms=time_ms)
    cid = data.get("capture_id")
    payload = json.dumps(env).encode()
    return EventRow(env["id"], env["type"], env["source"], seq, env["time"], time_ms, time_ms, "t", False, cid, payload)


def _capture_events(rnd: random.Random, cid: str, ms: int) -> list[tuple[str, dict, int]]:
    """One capture's events in some arrival order: (type, data, envelope time)."""
    kind = rnd.choice(["full", "full", "no_trigger", "frames_first", "deleted_only", "retriggered"])
    if kind == "deleted_only":
        d = {"label": "cam0", "path": f"cam0/{ms}.jxl", "capture_id": cid, "stored_event_id": "gone"}
        return [(DELETED, {**d, "unix_ms": ms, "bytes": 10, "reason": "max_age"}, ms + 5000)]
    labels = [f"cam{i}" for i in range(rnd.randint(1, 3))]
    out: list[tuple[str, dict, int]] = [(FRAME, frame(cid, lab, ms), ms + 90) for lab in labels]
    out += [(STORED, stored(cid, lab, ms), ms + rnd.randint(200, 4000)) for lab in labels]
    if kind != "no_trigger":
        trig = (TRIGGER, trigger(cid, ms), ms)
        out.insert(rnd.randint(1, len(out)) if kind == "frames_first" else 0, trig)
    if kind == "retriggered":
        out.append((TRIGGER, trigger(cid, ms + 1, yaw=99.0), ms + 1))
    if rnd.random() < 0.3:  # an error and a scheduler state naming the capture: not catalogue events
        out.append(("fgc.error.v1", {"code": "x", "message": "m", "capture_id": cid}, ms + 10))
        out.append(("fgc.scheduler.state.v1", {"phase": "capturing", "capture_id": cid}, ms + 20))
    return out


@pytest.fixture(scope="module")
def catalog_db(tmp_path_factory):
    """~120 captures, each one's events spread over the arrival of its neighbours', with telemetry between."""
    rnd = random.Random(7)
    streams = [_capture_events(rnd, f"cap{i:03d}", T0 + i * 2000) for i in range(120)]
    pending: list[list[tuple[str, dict, int]]] = []
    rows: list[EventRow] = []
    seq = 0
    while streams or pending:
        if streams and (not pending or rnd.random() < 0.4):
            pending.append(streams.pop(0))
        lane = rnd.choice(pending)  # one event of a capture still in flight
        etype, data, ms = lane.pop(0)
        if not lane:
            pending.remove(lane)
        seq += 1
        rows.append(_row(etype, data, seq, ms))
        if rnd.random() < 0.5:
            seq += 1
            rows.append(_row("fgc.motor.cmd.v1", {"command_id": f"c{seq}", "action": "stop"}, seq, ms))
    path = tmp_path_factory.mktemp("catalog") / "events.sqlite"
    store = EventStore(path, "NORMAL")
    store.open()
    with store.transaction():
        store.insert_events(rows)
    store.close()
    conn = query.connect(path)
    yield conn, rows
    conn.close()


def _plain_ids(conn: sqlite3.Connection, until_ms: int | None = None, since_ms: int | None = None) -> list[str]:
    """The catalog's definition, stated without any index in mind."""
    types = ",".join("?" * len(CAPTURE_TYPES))
    sql = f"SELECT capture_id, min(pos) FROM events WHERE type IN ({types}) AND capture_id IS NOT NULL"
    args: list = [str(t) for t in CAPTURE_TYPES]
    if until_ms is not None:
        sql += " AND time_ms < ?"
        args.append(until_ms)
    if since_ms is not None:
        sql += " AND time_ms >= ?"
        args.append(since_ms)
    return [r[0] for r in conn.execute(sql + " GROUP BY capture_id ORDER BY min(pos) DESC", args)]


def _plain_catalog(conn: sqlite3.Connection) -> dict:
    rows = conn.execute("SELECT type, id, payload FROM events ORDER BY pos").fetchall()
    return project((t, i, json.loads(p)["data"]) for t, i, p in rows)


def test_the_store_has_what_the_test_is_about(catalog_db):
    conn, _ = catalog_db
    caps = _plain_catalog(conn)
    assert any(c.trigger_ms is None and c.files for c in caps.values())  # no trigger
    assert any(not c.frames and not c.files for c in caps.values())  # a deletion only
    first_type = conn.execute(
        "SELECT type FROM events e WHERE capture_id IS NOT NULL AND pos = "
        "(SELECT min(pos) FROM events WHERE capture_id = e.capture_id)"
    ).fetchall()
    assert {str(FRAME), str(TRIGGER)} <= {t for (t,) in first_type}
    plan = conn.execute(
        "EXPLAIN QUERY PLAN SELECT pos, capture_id FROM events INDEXED BY events_capture_order "
        "WHERE capture_id IS NOT NULL ORDER BY pos DESC"
    ).fetchall()
    assert "TEMP B-TREE" not in str(plan)


@pytest.mark.parametrize("limit", [0, 1, 2, 7, 50, 119, 120, 500])
def test_newest_pages_are_the_plain_definition(catalog_db, limit):
    conn, _ = catalog_db
    want_ids = _plain_ids(conn)[:limit]
    got = query.captures(conn, limit=limit)
    assert [c.capture_id for c in got] == want_ids
    plain = _plain_catalog(conn)
    assert [c.to_dict() for c in got] == [plain[i].to_dict() for i in want_ids]


@pytest.mark.parametrize("offset", [0, 3, 49, 115, 130])
def test_dashboard_pages_and_total_are_the_plain_definition(catalog_db, offset):
    conn, _ = catalog_db
    plain = _plain_ids(conn)
    page = query.capture_page(conn, offset=offset, limit=10)
    assert page.total == len(plain)
    assert [c.capture_id for c in page.captures] == plain[offset : offset + 10]


def test_pages_older_than_a_time_and_ranges_are_the_plain_definition(catalog_db):
    conn, _ = catalog_db
    rnd = random.Random(3)
    for _ in range(25):
        until = T0 + rnd.randrange(0, 250_000)
        plain = _plain_ids(conn, until)
        assert [c.capture_id for c in query.captures(conn, until_ms=until, limit=20)] == plain[:20]
        page = query.capture_page(conn, until_ms=until, offset=5, limit=20)
        assert (page.total, [c.capture_id for c in page.captures]) == (len(plain), plain[5:25])
        since = until - rnd.randrange(1, 60_000)
        in_range = [c.capture_id for c in query.captures(conn, since_ms=since, until_ms=until)]
        assert in_range == _plain_ids(conn, until, since) and in_range


def test_a_database_without_the_index_is_read_the_plain_way(catalog_db, tmp_path):
    conn, rows = catalog_db
    old = tmp_path / "old.sqlite"
    store = EventStore(old, "NORMAL")
    store.open()
    with store.transaction():
        store.insert_events(rows)
    store.conn.execute("DROP INDEX events_capture_order")  # as a recorder before it left the file
    store.close()
    reader = query.connect(old)
    assert [c.capture_id for c in query.captures(reader, limit=30)] == _plain_ids(conn)[:30]
    assert query.capture_page(reader, limit=5).total == len(_plain_ids(conn))
    reader.close()
    store.open()  # the recorder's next start adds it
    assert store.conn.execute("SELECT 1 FROM sqlite_master WHERE name = 'events_capture_order'").fetchone()
    store.close()
