"""EventStore.insert_events on a real SQLite file: one executemany a batch, and exactly the new rows back
(duplicates in the batch and against the store dropped, the first copy kept), files for stored images."""

from __future__ import annotations

import json
from dataclasses import replace

from fgc_common.schemas import store as schema_store
from recorder.classify import EventRow, Received, classify
from recorder.store import EventStore

from .helpers import cmd, envelope, stored


def _rows(n: int, start: int = 1) -> list[EventRow]:
    out = []
    for i in range(start, start + n):
        env = envelope("fgc.motor.cmd.v1", cmd(i), i, time_ms=1_700_000_000_000 + i)
        row = classify(Received("fgc/rig1/motor/cmd", json.dumps(env).encode(), False, 5), schema_store(), "rig1")
        assert isinstance(row, EventRow)
        out.append(row)
    return out


def test_new_rows_are_reported_exactly_with_duplicates_anywhere(tmp_path):
    s = EventStore(tmp_path / "e.sqlite", "NORMAL")
    s.open()
    first = _rows(5)
    with s.transaction():
        assert s.insert_events(first) == first
    more = _rows(4, start=6)
    # already stored, new, a copy of a new one later in the batch (a redelivery), new, stored again
    batch = [first[1], more[0], more[1], replace(more[0], received_ms=99), more[2], first[4], more[3]]
    with s.transaction():
        new = s.insert_events(batch)
    assert new == more and [r.received_ms for r in new] == [5, 5, 5, 5]
    with s.transaction():
        assert s.insert_events([first[0], more[3]]) == [] and s.insert_events([]) == []
    ids = [i for (i,) in s.conn.execute("SELECT id FROM events ORDER BY pos")]
    assert ids == [r.id for r in first + more]
    s.close()


def test_a_stored_image_gets_its_file_row_from_the_data_parsed_once(tmp_path):
    s = EventStore(tmp_path / "e.sqlite", "NORMAL")
    s.open()
    env = envelope("fgc.image.stored.v1", stored("capA", "cam0", 1_700_000_000_123), 1)
    msg = Received("fgc/rig1/image/cam0/stored", json.dumps(env).encode(), False, 7)
    row = classify(msg, schema_store(), "rig1")
    assert isinstance(row, EventRow) and row.parsed_data == env["data"]
    unparsed = replace(row, parsed_data=None)  # a row made without classify: the payload is read
    with s.transaction():
        assert s.insert_events([row, unparsed]) == [row]
    files = s.conn.execute("SELECT path, capture_id, bytes, event_id, stored_ms FROM files").fetchall()
    assert files == [("cam0/1700000000123.jxl", "capA", 1234, env["id"], 7)]
    s.close()
