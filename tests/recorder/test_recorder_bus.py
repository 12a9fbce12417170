"""The recorder against a real Mosquitto: stored exactly once, rejects kept, gaps reported, restarts resume."""

from __future__ import annotations

import json

import pytest

from fgc_common.config import load_config
from fgc_common.schemas import store
from recorder import query
from recorder.config import RecorderSettings
from recorder.service import Recorder

from .helpers import CMD_TOPIC, TRIGGER_TOPIC, cmd, db_count, envelope, raw, stored_ids, trigger, wait_until

pytestmark = pytest.mark.integration


@pytest.fixture
def recorder(rig_config):
    started: list[Recorder] = []

    def make(**overrides) -> Recorder:
        cfg = load_config("recorder", RecorderSettings, rig_config(recorder={"gap_grace_ms": 0, **overrides}))
        r = Recorder(cfg)
        r.start()
        started.append(r)
        return r

    yield make
    for r in started:
        r.stop()


def db_of(r: Recorder):
    return r.store.path


def test_every_event_once_even_when_published_twice(recorder, probe):
    r = recorder()
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
    envs = [envelope("fgc.motor.cmd.v1", cmd(i), i + 1) for i in range(300)]
    for env in envs:
        probe.send_raw(CMD_TOPIC, raw(env))
    for env in envs[::3]:  # the same ids again: a QoS 1 redelivery or a replay
        probe.send_raw(CMD_TOPIC, raw(env))
    db = db_of(r)
    wait_until(lambda: r.counters.duplicates >= 100, what="the duplicates to arrive")
    ids = stored_ids(db)
    assert ids == [e["id"] for e in envs]  # once each, in arrival order
    conn = query.connect(db)
    got = query.events(conn, types=["fgc.motor.cmd.v1"], source="fgc/rig1/tester")
    assert len(got) == 300 and got[5].envelope == envs[5] and got[5].payload == raw(envs[5])
    assert got[5].topic == CMD_TOPIC and got[5].sequence == 6 and not got[5].retained
    # the recorder's own retained status is stored too, flagged as retained when it came from the broker's store
    assert query.count_events(conn, types=["fgc.service.status.v1"], source="fgc/rig1/recorder") >= 1
    assert db_count(db, "SELECT count(*) FROM gaps") == 0


def test_invalid_messages_land_in_rejected_and_nothing_else_changes(recorder, probe):
    r = recorder()
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
    bad = [
        (CMD_TOPIC, b"{not json", "input.malformed_json"),
        (CMD_TOPIC, b"\x00\xff binary", "input.not_utf8"),
        (CMD_TOPIC, b'{"specversion": "1.0"}', "input.invalid_envelope"),
        (CMD_TOPIC, raw(envelope("fgc.motor.cmd.v1", {"action": "dance"}, 1)), "input.invalid_data"),
        (CMD_TOPIC, b"y" * (70 * 1024), "input.too_large"),
        (TRIGGER_TOPIC, raw(envelope("fgc.motor.cmd.v1", cmd(1), 2)), "input.topic_mismatch"),
        ("fgc/rig1/nobody/reads/this", b"garbage", "input.malformed_json"),
    ]
    for topic, payload, _ in bad:
        probe.send_raw(topic, payload)
    probe.send_raw(CMD_TOPIC, b"{not json")  # the same bad message again: one row, counted twice
    good = envelope("fgc.motor.cmd.v1", cmd(9), 3)
    probe.send_raw(CMD_TOPIC, raw(good))
    db = db_of(r)
    wait_until(lambda: stored_ids(db) == [good["id"]], what="the valid event after the bad ones")
    rows = query.rejected(query.connect(db))
    assert sorted((x["topic"], x["code"]) for x in rows) == sorted((t, c) for t, _, c in bad)
    assert {x["payload"] for x in rows} == {p for _, p, _ in bad}
    assert [x["count"] for x in rows if x["payload"] == b"{not json"] == [2]
    # the recorder reports only the message on the topic no service consumes; consumers report the rest
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.json["source"] == "fgc/rig1/recorder")
    assert err[0].data["topic"] == "fgc/rig1/nobody/reads/this" and err[0].data["input"] == "garbage"
    store().validate_event(err[0].json)
    wait_until(
        lambda: db_count(db, "SELECT count(*) FROM events WHERE type = 'fgc.error.v1'") == 1,
        what="the recorder's own error event to be recorded too",
    )
    assert len(probe.of_type("fgc.error.v1")) == 1
    assert r.counters.rejected == 8


def test_gaps_are_published_and_stored_and_restarts_are_not_gaps(recorder, probe):
    r = recorder()
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
    src = "fgc/rig1/gappy"
    for seq in (1, 2, 3, 6, 7, 0, 8, 1, 2):  # 4, 5 lost; 0 a last will; then a restart at 1
        probe.send_raw(CMD_TOPIC, raw(envelope("fgc.motor.cmd.v1", cmd(seq), seq, source=src)))
    gap = probe.wait_type("fgc.recorder.gap.v1")[0]
    assert gap.data == {"source": src, "expected": 4, "received": 6, "missing": 2}
    assert gap.json["source"] == "fgc/rig1/recorder"
    db = db_of(r)
    wait_until(lambda: db_count(db, "SELECT count(*) FROM events WHERE source = ?", (src,)) == 9, what="all 9")
    assert query.gaps(query.connect(db)) == [
        {"source": src, "expected": 4, "received": 6, "missing": 2, "detected_ms": gap_ms(db)}
    ]
    assert len(probe.of_type("fgc.recorder.gap.v1")) == 1


def gap_ms(db) -> int:
    return db_count(db, "SELECT detected_ms FROM gaps")


def test_restart_resumes_the_gap_state_and_keeps_the_store(rig_config, probe):
    cfg = load_config("recorder", RecorderSettings, rig_config(recorder={"gap_grace_ms": 0}))
    src = "fgc/rig1/resumed"
    r = Recorder(cfg)
    r.start()
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
    for seq in (1, 2, 3):
        probe.send_raw(CMD_TOPIC, raw(envelope("fgc.motor.cmd.v1", cmd(seq), seq, source=src)))
    wait_until(
        lambda: db_count(r.store.path, "SELECT count(*) FROM events WHERE source = ?", (src,)) == 3, what="3 stored"
    )
    r.stop()
    r2 = Recorder(cfg)
    r2.start()
    probe.send_raw(CMD_TOPIC, raw(envelope("fgc.motor.cmd.v1", cmd(5), 5, source=src)))
    try:
        gap = probe.wait_type("fgc.recorder.gap.v1")[0]
        assert gap.data == {"source": src, "expected": 4, "received": 5, "missing": 1}
        assert db_count(r2.store.path, "SELECT count(*) FROM events WHERE source = ?", (src,)) == 4
    finally:
        r2.stop()


def test_capture_catalog_from_live_events(recorder, probe):
    from .helpers import frame, stored

    r = recorder()
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
    probe.send(TRIGGER_TOPIC, "fgc.camera.trigger.v1", trigger("cap42", unix_ms=1_700_000_000_500))
    for label in ("cam0", "cam1"):
        probe.send(f"fgc/rig1/camera/{label}/frame", "fgc.camera.frame.v1", frame("cap42", label))
        probe.send(f"fgc/rig1/image/{label}/stored", "fgc.image.stored.v1", stored("cap42", label, size=100))
    conn = query.connect(r.store.path)
    wait_until(lambda: query.count_events(conn, capture_id="cap42") == 5, what="5 capture events")
    caps = query.captures(conn)
    assert [c.capture_id for c in caps] == ["cap42"]
    d = caps[0].to_dict()
    assert d["cameras"] == ["cam0", "cam1"] and d["complete"] and d["total_bytes"] == 200
    assert d["trigger_ms"] == 1_700_000_000_500
    json.dumps(d)  # the dashboard and --json need it serialisable


def test_disk_full_is_reported_once_and_nothing_is_lost_or_acked_early(recorder, probe):
    r = recorder()
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
    conn = r.store.conn
    pages = conn.execute("PRAGMA page_count").fetchone()[0]
    conn.execute(f"PRAGMA max_page_count={pages}")  # a real SQLITE_FULL from here on
    envs = [envelope("fgc.motor.cmd.v1", dict(cmd(i), command_id="x" * 64), i + 1) for i in range(150)]
    for env in envs:
        probe.send_raw(CMD_TOPIC, raw(env))
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "storage.write_failed")
    assert "full" in err[0].data["message"]
    held = len(stored_ids(r.store.path))  # what fitted in the last free pages
    wait_until(lambda: r.counters.failures >= 3, what="retries")
    assert len(stored_ids(r.store.path)) == held < 150
    conn.execute("PRAGMA max_page_count=1073741823")  # space again: the held batch and the rest go in
    wait_until(lambda: len(stored_ids(r.store.path)) == 150, what="all 150 after the disk has room")
    assert stored_ids(r.store.path) == [e["id"] for e in envs]
    assert len(probe.of_type("fgc.error.v1")) == 1  # one report for the whole outage


def test_bad_config_and_a_file_that_is_not_a_database_fail_at_start_with_a_clear_message(rig_config, tmp_path):
    import subprocess
    import sys

    from tests.fixtures.broker import REPO

    cfg = rig_config(recorder={"batch_max": 0})
    out = subprocess.run(
        [sys.executable, "-m", "recorder", "--config", str(cfg)], cwd=REPO, capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 2 and "[recorder] batch_max" in out.stderr
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not a database" * 100)
    from recorder.store import EventStore, StoreError

    with pytest.raises(StoreError, match=r"junk\.sqlite: cannot open the event database"):
        EventStore(junk).open()


def test_retained_messages_from_before_the_recorder_are_not_gaps(broker, probe, recorder):
    src = "fgc/rig1/scheduler"
    # the scheduler has been running a while: its retained state carries a high sequence number
    probe.send_raw(
        "fgc/rig1/scheduler/status",
        raw(
            envelope(
                "fgc.service.status.v1", {"service": "scheduler", "state": "online", "version": "0.1.0"}, 1, source=src
            )
        ),
        retain=True,
    )
    state = {"control_code": 0, "active": True, "phase": "idle", "grid_index": 0, "grid_direction": 1,
             "grid_size": 1, "interval_s": 2.0}  # fmt: skip
    retained_state = raw(envelope("fgc.scheduler.state.v1", state, 57, source=src))
    probe.send_raw("fgc/rig1/scheduler/state", retained_state, retain=True)
    r = recorder()
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
    for seq in (58, 59):
        probe.send_raw(CMD_TOPIC, raw(envelope("fgc.motor.cmd.v1", cmd(seq), seq, source=src)))
    wait_until(
        lambda: db_count(r.store.path, "SELECT count(*) FROM events WHERE source = ?", (src,)) == 4,
        what="2 retained + 2 live",
    )
    assert db_count(r.store.path, "SELECT count(*) FROM events WHERE retained = 1 AND source = ?", (src,)) == 2
    assert db_count(r.store.path, "SELECT count(*) FROM gaps") == 0
    assert probe.of_type("fgc.recorder.gap.v1") == []
