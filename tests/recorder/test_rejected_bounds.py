"""The disk cannot fill through `rejected`: the broker refuses a packet far above the event limit, the store
keeps a prefix, the length and the sha256 of a rejected input instead of all of it, and the table is
capped by bytes (the oldest rows go)."""

from __future__ import annotations

import hashlib
import json
import sqlite3

import pytest

from fgc_common.provision import MAX_PACKET_BYTES
from fgc_common.schemas import MAX_PAYLOAD_BYTES
from fgc_testing.fakebus import FakeBus
from recorder import query
from recorder.classify import Received
from recorder.config import RecorderSettings
from recorder.service import Recorder, bus_options
from recorder.store import REJECTED_COST
from tests.harness.broker import BASE_CONF
from tests.harness.bus_probe import RawClient
from tests.harness.fakes import service_config
from tests.harness.wait import wait_until

from .helpers import db_count

TOPIC = "fgc/rig1/nobody/listens"


def recorder(fake_broker, tmp_path, **retention) -> Recorder:
    s = RecorderSettings(
        db_path=str(tmp_path / "events.sqlite"), gap_grace_ms=0, synchronous="NORMAL", retention=retention
    )
    r = Recorder(service_config("recorder", s), bus=FakeBus(fake_broker, "rig1", "recorder", options=bus_options(s)))
    r.bus.start()
    r.store.open()
    return r


def bad(i: int, size: int) -> bytes:
    """Invalid JSON of `size` bytes, distinct for each i."""
    head = b"{not json %d " % i
    return head + b"x" * (size - len(head))


def test_a_rejected_input_is_kept_as_prefix_length_and_sha256_not_whole(fake_broker, tmp_path):
    r = recorder(fake_broker, tmp_path)
    try:
        payload = bad(1, 60 * 1024)
        r._flush_until_done([(None, Received(TOPIC, payload, False, 1))])
        [row] = query.rejected(r.store.conn)
        assert row["payload"] == payload[:1024] and row["payload_bytes"] == len(payload)
        assert row["payload_sha256"] == hashlib.sha256(payload).hexdigest()
        assert row["code"] == "input.malformed_json"
        r._flush_until_done([(None, Received(TOPIC, payload, False, 2))])  # the same again: counted, one row
        assert [x["count"] for x in query.rejected(r.store.conn)] == [2]
    finally:
        r.store.close()


def test_the_rejected_table_is_capped_by_bytes_and_keeps_the_newest(fake_broker, tmp_path):
    cap = 256 * 1024
    r = recorder(fake_broker, tmp_path, rejected_max_bytes=cap)
    try:
        for start in range(0, 600, 50):  # 600 distinct bad messages, 64 KiB each: 38 MB if kept whole
            batch = [(None, Received(TOPIC, bad(i, MAX_PAYLOAD_BYTES), False, i)) for i in range(start, start + 50)]
            r._flush_until_done(batch)
        held = r.store.conn.execute(f"SELECT coalesce(sum({REJECTED_COST}), 0) FROM rejected").fetchone()[0]
        assert 0.5 * cap < held <= cap
        assert held == r.store.rejected_bytes()
        kept = [row["payload"][: len(b"{not json 599")] for row in query.rejected(r.store.conn)]
        assert kept[0] == b"{not json 599"  # the newest is there, the oldest went
        assert not any(k.startswith(b"{not json 0 ") for k in kept)
        assert r.counters.rejected == 600 and r.counters.failures == 0
    finally:
        r.store.close()
    size = sum(p.stat().st_size for p in tmp_path.glob("events.sqlite*"))
    assert size < 8 * 1024 * 1024, f"{size} bytes on disk for a {cap}-byte table (WAL included)"


def test_the_broker_refuses_a_packet_far_above_the_event_limit(broker, rig_config, stack):
    assert "max_packet_size" not in BASE_CONF.read_text().replace("# max_packet_size", "")  # generated only
    assert f"max_packet_size {MAX_PACKET_BYTES}" in broker.conf.read_text()
    assert MAX_PAYLOAD_BYTES < MAX_PACKET_BYTES <= MAX_PAYLOAD_BYTES + 16 * 1024
    cfg = rig_config()
    db = cfg.parent / "run" / "events.sqlite"
    stack(cfg).start("recorder")
    own_status = "SELECT count(*) FROM events WHERE topic = 'fgc/rig1/recorder/status'"
    wait_until(lambda: db_count(db, own_status) >= 1, 20, "the recorder storing its own status")
    clients = [RawClient(broker.host, broker.port, *broker.login(n), client_id=n) for n in ("watcher", "sender")]
    watcher, sender = (c.connect() for c in clients)
    try:
        assert watcher.accepted and sender.accepted
        watcher.subscribe(TOPIC)
        # just over the event limit: delivered, rejected by the recorder as too large, kept as a prefix
        assert sender.publish(TOPIC, bad(1, MAX_PAYLOAD_BYTES + 1)) == 0
        watcher.wait(lambda: watcher.messages, 10, "the message just over the limit")
        # 1 MiB (the old limit): the broker drops the sender instead of queueing it for anyone
        sender.c.publish(TOPIC, bad(2, 1024 * 1024), qos=1)
        sender.wait(lambda: sender.disconnects, 10, "the broker to disconnect the sender")
        assert watcher.publish(TOPIC, b"{after", qos=1) == 0
        watcher.wait(lambda: len(watcher.messages) == 2, 10, "a later message")
    finally:
        for c in clients:
            c.close()
    assert [m.payload[:11] for m in watcher.messages] == [b"{not json 1", b"{after"]  # never the 1 MiB one
    sql = "SELECT count(*) FROM rejected WHERE code = 'input.too_large'"
    wait_until(lambda: db_count(db, sql) == 1, 20, "the recorder to keep the message just over the limit")
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        length, stored = conn.execute(
            "SELECT payload_bytes, length(payload) FROM rejected WHERE code = 'input.too_large'"
        ).fetchone()
    finally:
        conn.close()
    assert (length, stored) == (MAX_PAYLOAD_BYTES + 1, 1024)


@pytest.mark.parametrize("prefix", [0, 16])
def test_the_prefix_length_is_a_setting(fake_broker, tmp_path, prefix):
    s = RecorderSettings(db_path=str(tmp_path / "events.sqlite"), rejected_prefix_bytes=prefix)
    r = Recorder(service_config("recorder", s), bus=FakeBus(fake_broker, "rig1", "recorder", options=bus_options(s)))
    r.bus.start()
    r.store.open()
    try:
        r._flush_until_done([(None, Received(TOPIC, json.dumps({"x": "y" * 100}).encode(), False, 1))])
        assert len(query.rejected(r.store.conn)[0]["payload"]) == prefix
    finally:
        r.store.close()
