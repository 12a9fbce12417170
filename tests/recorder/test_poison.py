"""The recorder against a real Mosquitto: poison never stalls it, a bad message is split out of its
batch, and a storage failure (a locked database) is retried, not mistaken for a bad message."""

from __future__ import annotations

import sqlite3

import pytest

from fgc_common.config import load_config
from recorder import service as recorder_service
from recorder.classify import EventRow, Received
from recorder.config import RecorderSettings
from recorder.service import Recorder
from tests.harness.wait import wait_until

from .helpers import CMD_TOPIC, cmd, envelope, raw, stored_ids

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


def online(probe):
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")


def rejected_codes(db) -> list[str]:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return [r[0] for r in conn.execute("SELECT code FROM rejected ORDER BY pos")]
    finally:
        conn.close()


def test_a_20000_level_array_on_any_topic_is_rejected_and_the_store_goes_on(recorder, probe):
    r = recorder()
    online(probe)
    bomb = b"[" * 20_000 + b"]" * 20_000
    probe.send_raw("fgc/rig1/x", bomb)
    probe.send_raw(CMD_TOPIC, b'{"a": 1, "a": 2}')
    probe.send_raw(CMD_TOPIC, b"[" * 5000 + b"]" * 5000)
    good = [envelope("fgc.motor.cmd.v1", cmd(i), i) for i in range(1, 6)]
    for env in good:
        probe.send_raw(CMD_TOPIC, raw(env))
    wait_until(lambda: stored_ids(r.store.path) == [e["id"] for e in good], what="the good events after the poison")
    assert rejected_codes(r.store.path) == ["input.too_deep", "input.duplicate_key", "input.too_deep"]
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["topic"] == "fgc/rig1/x")
    assert err[0].data["code"] == "input.too_deep" and err[0].data["input_bytes"] == 40_000
    assert r.counters.failures == 0


def test_a_message_the_database_refuses_is_split_out_and_the_rest_is_stored(rig_config, monkeypatch):
    real = recorder_service.classify

    def classify_with_an_unstorable_row(msg, schemas, rig):
        row = real(msg, schemas, rig)
        if isinstance(row, EventRow) and row.sequence == 13:  # SQLite INTEGER cannot hold it: OverflowError
            row = EventRow(**{**row.__dict__, "sequence": 2**70})
        return row

    monkeypatch.setattr(recorder_service, "classify", classify_with_an_unstorable_row)
    r = Recorder(load_config("recorder", RecorderSettings, rig_config(recorder={"gap_grace_ms": 0})))
    r.store.open()  # the writer's own path, without a broker: one batch of 30 with one bad message
    envs = [envelope("fgc.motor.cmd.v1", cmd(i), i) for i in range(1, 31)]
    r._flush_until_done([(None, Received(CMD_TOPIC, raw(e), False, 1000 + i)) for i, e in enumerate(envs)])
    assert stored_ids(r.store.path) == [e["id"] for e in envs if e["sequence"] != 13]
    assert rejected_codes(r.store.path) == ["recorder.unstorable"]
    assert r.counters.unstorable == 1 and r.counters.splits >= 4 and r.counters.failures == 0
    r.store.close()


def test_a_locked_database_is_a_storage_failure_retried_until_it_is_free(recorder, probe):
    r = recorder(busy_timeout_s=0.2)
    online(probe)
    blocker = sqlite3.connect(r.store.path, isolation_level=None, timeout=10)  # waits out a commit in progress
    blocker.execute("BEGIN EXCLUSIVE")
    envs = [envelope("fgc.motor.cmd.v1", cmd(i), i) for i in range(1, 11)]
    for env in envs:
        probe.send_raw(CMD_TOPIC, raw(env))
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "storage.write_failed")
    assert "locked" in err[0].data["message"]
    wait_until(lambda: r.counters.failures >= 2, what="retries")
    blocker.execute("ROLLBACK")
    blocker.close()
    wait_until(lambda: stored_ids(r.store.path) == [e["id"] for e in envs], what="all ten once the lock is gone")
    assert rejected_codes(r.store.path) == [] and r.counters.unstorable == 0
