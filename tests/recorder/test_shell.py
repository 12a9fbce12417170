"""The recorder's shell on the FakeBus with a real SQLite store: messages in -> rows, acks only after the
commit, exact gap and error events out. The writer thread is the real one, so the test waits on the
fake broker (acks and publishes notify it) instead of sleeping."""

from __future__ import annotations

import json

import pytest

from fgc_common.registry import ErrorCode, EventType
from fgc_testing.fakebus import FakeBroker, FakeBus
from recorder import query
from recorder.config import RecorderSettings
from recorder.service import Recorder, build, bus_options
from tests.harness.fakes import client, service_config

from .helpers import CMD_TOPIC, TRIGGER_TOPIC, cmd, db_count, envelope, frame, raw, stored, stored_ids, trigger

T = EventType
CLIENT = "fgc-rig1-recorder"


class Rig:
    def __init__(self, broker: FakeBroker, tmp_path, **settings):
        s = RecorderSettings(**{"db_path": str(tmp_path / "events.sqlite"), "gap_grace_ms": 0, **settings})
        self.broker = broker
        self.r = Recorder(
            service_config("recorder", s), bus=FakeBus(broker, "rig1", "recorder", options=bus_options(s))
        )
        self.db = tmp_path / "events.sqlite"

    def acked(self) -> int:
        return sum(1 for c, _ in self.broker.acks if c == CLIENT)

    def wait_acked(self, n: int, what: str) -> None:
        self.broker.wait_for(lambda: self.acked() >= n, 20, what)

    def out(self, event_type: str | None = None) -> list:
        return [m for m in self.broker.sent_by("recorder", event_type) if m.type != T.SERVICE_STATUS]


@pytest.fixture
def rig(fake_broker, tmp_path):
    r = Rig(fake_broker, tmp_path)
    r.r.start()
    r.wait_acked(1, "its own online status stored")  # it records its own status too
    yield r
    r.r.stop()


def test_every_event_once_and_each_acked_only_after_its_commit(rig, fake_broker):
    envs = [envelope(T.MOTOR_CMD, cmd(i), i + 1) for i in range(300)]
    for env in envs:
        fake_broker.inject(CMD_TOPIC, raw(env))
    for env in envs[::3]:  # the same ids again: a QoS 1 redelivery or a replay
        fake_broker.inject(CMD_TOPIC, raw(env))
    rig.wait_acked(1 + 400, "every message acked")
    assert stored_ids(rig.db) == [e["id"] for e in envs]  # once each, in arrival order
    assert rig.r.counters.duplicates == 100
    got = query.events(query.connect(rig.db), types=[T.MOTOR_CMD], source="fgc/rig1/tester")
    assert got[5].envelope == envs[5] and got[5].payload == raw(envs[5]) and not got[5].retained
    assert rig.out() == [] and db_count(rig.db, "SELECT count(*) FROM gaps") == 0
    # acks go out in the order the messages came (MQTT requires it for QoS 1)
    mids = [mid for c, mid in fake_broker.acks if c == CLIENT]
    assert mids == sorted(mids)


def test_invalid_messages_are_kept_as_rejected_and_only_an_unowned_topic_gets_an_error(rig, fake_broker):
    bad = [
        (CMD_TOPIC, b"{not json", ErrorCode.INPUT_MALFORMED_JSON),
        (CMD_TOPIC, b"\x00\xff binary", ErrorCode.INPUT_NOT_UTF8),
        (CMD_TOPIC, b'{"specversion": "1.0"}', ErrorCode.INPUT_INVALID_ENVELOPE),
        (CMD_TOPIC, raw(envelope(T.MOTOR_CMD, {"action": "dance"}, 1)), ErrorCode.INPUT_INVALID_DATA),
        (CMD_TOPIC, b"y" * (70 * 1024), ErrorCode.INPUT_TOO_LARGE),
        (TRIGGER_TOPIC, raw(envelope(T.MOTOR_CMD, cmd(1), 2)), ErrorCode.INPUT_TOPIC_MISMATCH),
        ("fgc/rig1/nobody/reads/this", b"garbage", ErrorCode.INPUT_MALFORMED_JSON),
    ]
    for topic, payload, _ in bad:
        fake_broker.inject(topic, payload)
    fake_broker.inject(CMD_TOPIC, b"{not json")  # the same bad message again: one row, counted twice
    good = envelope(T.MOTOR_CMD, cmd(9), 3)
    fake_broker.inject(CMD_TOPIC, raw(good))
    rig.wait_acked(1 + len(bad) + 2, "every message acked")
    assert stored_ids(rig.db) == [good["id"]]
    rows = query.rejected(query.connect(rig.db))
    assert sorted((x["topic"], x["code"]) for x in rows) == sorted((t, c) for t, _, c in bad)
    assert [x["count"] for x in rows if x["payload"] == b"{not json"] == [2]
    # consumers report bad input on their own topics; the recorder only the topic nobody consumes
    (err,) = rig.out()
    assert (err.type, err.data["code"], err.data["topic"], err.data["input"]) == (
        T.ERROR,
        ErrorCode.INPUT_MALFORMED_JSON,
        "fgc/rig1/nobody/reads/this",
        "garbage",
    )
    assert rig.r.counters.rejected == 8


def test_a_gap_is_one_exact_event_and_restarts_and_wills_are_not_gaps(rig, fake_broker):
    src = "fgc/rig1/gappy"
    for seq in (1, 2, 3, 6, 7, 0, 8, 1, 2):  # 4, 5 lost; 0 a last will; then a restart at 1
        fake_broker.inject(CMD_TOPIC, raw(envelope(T.MOTOR_CMD, cmd(seq), seq, source=src)))
    rig.broker.wait_for(lambda: rig.out(T.RECORDER_GAP), 20, "the gap event")
    rig.wait_acked(1 + 9, "all 9 acked")
    (gap,) = rig.out()
    assert (gap.type, gap.data) == (T.RECORDER_GAP, {"source": src, "expected": 4, "received": 6, "missing": 2})
    assert db_count(rig.db, "SELECT count(*) FROM events WHERE source = ?", (src,)) == 9
    assert [g["missing"] for g in query.gaps(query.connect(rig.db))] == [2]


def test_retained_messages_from_before_the_recorder_are_not_gaps(fake_broker, tmp_path):
    src = "fgc/rig1/scheduler"
    status = {"service": "scheduler", "state": "online", "version": "0.1.0"}
    fake_broker.inject("fgc/rig1/scheduler/status", raw(envelope(T.SERVICE_STATUS, status, 1, source=src)), retain=True)
    # the scheduler has been running a while: its retained state carries a high sequence number (a
    # retained motor command would be a stale copy, kept in `rejected`: input.retained)
    state = {"control_code": 0, "active": True, "phase": "idle", "grid_index": 0, "grid_direction": 1,
             "grid_size": 1, "interval_s": 2.0}  # fmt: skip
    fake_broker.inject("fgc/rig1/scheduler/state", raw(envelope(T.SCHEDULER_STATE, state, 57, source=src)), retain=True)
    r = Rig(fake_broker, tmp_path)
    r.r.start()
    try:
        for seq in (58, 59):
            fake_broker.inject(CMD_TOPIC, raw(envelope(T.MOTOR_CMD, cmd(seq), seq, source=src)))
        r.wait_acked(2 + 2 + 1, "2 retained, 2 live and its own status")
        assert db_count(r.db, "SELECT count(*) FROM events WHERE retained = 1 AND source = ?", (src,)) == 2
        assert db_count(r.db, "SELECT count(*) FROM gaps") == 0 and r.out() == []
    finally:
        r.r.stop()


def test_capture_catalog_from_live_events(rig, fake_broker):
    scheduler, cameras, encoder = (client(fake_broker, s) for s in ("scheduler", "camera_service", "encoder_worker"))
    scheduler.publish(T.CAMERA_TRIGGER, trigger("cap42", unix_ms=1_700_000_000_500))
    for label in ("cam0", "cam1"):
        cameras.publish(T.CAMERA_FRAME, frame("cap42", label), label=label)
        encoder.publish(T.IMAGE_STORED, stored("cap42", label, size=100), label=label)
    rig.wait_acked(1 + 5, "5 capture events")
    (cap,) = query.captures(query.connect(rig.db))
    d = cap.to_dict()
    assert (d["capture_id"], d["cameras"], d["complete"], d["total_bytes"]) == ("cap42", ["cam0", "cam1"], True, 200)
    assert d["trigger_ms"] == 1_700_000_000_500
    json.dumps(d)  # the dashboard and --json need it serialisable


def test_disk_full_is_reported_once_and_nothing_is_acked_before_it_is_committed(rig, fake_broker):
    conn = rig.r.store.conn
    pages = conn.execute("PRAGMA page_count").fetchone()[0]
    conn.execute(f"PRAGMA max_page_count={pages}")  # a real SQLITE_FULL from here on
    acked_before = rig.acked()
    envs = [envelope(T.MOTOR_CMD, dict(cmd(i), command_id="x" * 64), i + 1) for i in range(150)]
    for env in envs:
        fake_broker.inject(CMD_TOPIC, raw(env))
    rig.broker.wait_for(lambda: rig.out(T.ERROR), 20, "the storage error")
    rig.broker.wait_for(lambda: rig.r.counters.failures >= 3, 20, "retries")
    held = len(stored_ids(rig.db))  # what fitted in the last free pages
    assert held < 150 and rig.acked() - acked_before <= held  # nothing acked that is not stored
    conn.execute("PRAGMA max_page_count=1073741823")  # room again: the held batch and the rest go in
    rig.wait_acked(acked_before + 150, "all 150 acked once stored")
    assert stored_ids(rig.db) == [e["id"] for e in envs]
    (err,) = rig.out()  # one report for the whole outage
    assert err.data["code"] == ErrorCode.STORAGE_WRITE_FAILED and "full" in err.data["message"]


def test_build_takes_the_bus_it_is_given(fake_broker, tmp_path):
    s = RecorderSettings(db_path=str(tmp_path / "e.sqlite"))
    bus = FakeBus(fake_broker, "rig1", "recorder", options=bus_options(s))
    assert build(service_config("recorder", s), bus=bus).bus is bus
