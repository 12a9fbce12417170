"""Retention in a running recorder: old images and the oldest under a free-space floor are deleted (and only
catalogued ones), each deletion an event stored, published and marked in the catalog; old telemetry pruned."""

from __future__ import annotations

import sqlite3
import time

import pytest

from fgc_common.clock import unix_ms
from fgc_common.config import load_config
from fgc_common.envelope import make_envelope
from recorder import query
from recorder.classify import Received
from recorder.config import RecorderSettings
from recorder.service import Recorder
from tests.harness.wait import wait_until

from .helpers import raw
from .test_reconcile import sidecar

pytestmark = pytest.mark.integration
DAY = 86_400_000


def files(db) -> dict[str, str]:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return dict(conn.execute("SELECT path, state FROM files"))
    finally:
        conn.close()


def test_images_past_their_age_are_deleted_as_events_and_strangers_are_kept(rig_config, tmp_path, probe):
    data = tmp_path / "data"
    now = unix_ms()
    sidecar(data, "old1", "cam0", now - 3 * DAY, b"a")
    sidecar(data, "old2", "cam1", now - 2 * DAY, b"b")
    sidecar(data, "new1", "cam0", now - 1000, b"c")
    stranger = data / "cam0" / f"{now - 5 * DAY}.jxl"  # no sidecar, not in the catalog: never touched
    stranger.write_bytes(b"someone else's")
    retention = {"image_max_age_days": 1.0, "check_s": 0.2}
    r = Recorder(load_config("recorder", RecorderSettings, rig_config(recorder={"retention": retention})))
    r.start()
    try:
        deleted = probe.wait_type("fgc.retention.deleted.v1", count=2, timeout=20)
        assert sorted(m.data["capture_id"] for m in deleted) == ["old1", "old2"]
        assert all(m.data["reason"] == "max_age" and m.data["age_s"] > 86400 for m in deleted)
        wait_until(lambda: sorted(v for v in files(r.store.path).values()) == ["deleted", "deleted", "present"])
        assert sorted(p.name for p in (data / "cam0").iterdir()) == sorted(
            [stranger.name, f"{now - 1000}.jxl", f"{now - 1000}.json"]
        )
        assert list((data / "cam1").iterdir()) == []
        caps = {c.capture_id: c for c in query.captures(query.connect(r.store.path))}
        assert caps["old1"].files["cam0"].deleted == "max_age" and caps["new1"].files["cam0"].deleted is None
        ids = {m.json["id"] for m in deleted}
        wait_until(lambda: r.counters.duplicates >= 2, what="the bus copies of the retention events, dropped")
        stored = {e.id for e in query.events(query.connect(r.store.path), types=["fgc.retention.deleted.v1"])}
        assert stored == ids
    finally:
        r.stop()


def test_a_free_space_floor_deletes_oldest_first_until_it_is_met_then_reports_when_nothing_is_left(
    rig_config, tmp_path, probe
):
    data = tmp_path / "data"
    now = unix_ms()
    for i in range(4):
        sidecar(data, f"c{i}", "cam0", now - (10 - i) * 1000, b"x" * 100)
    retention = {"min_free_bytes": 1000, "check_s": 0.2}
    r = Recorder(load_config("recorder", RecorderSettings, rig_config(recorder={"retention": retention})))

    def used() -> int:
        return sum(p.stat().st_size for p in (data / "cam0").glob("*"))

    disk = {"free": 10**9, "used": used()}
    r.retention.free = lambda _path: disk["free"] + disk["used"] - used()  # a disk that gains what is freed
    r.start()
    try:
        wait_until(lambda: len(files(r.store.path)) == 4, what="four catalogued images")
        disk["free"] = 999  # one byte short of the floor: the oldest image goes, and that is enough
        first = probe.wait_type("fgc.retention.deleted.v1", timeout=20)[0]
        assert first.data["capture_id"] == "c0" and first.data["reason"] == "min_free"
        time.sleep(0.6)  # under test: nothing more is deleted in the next retention passes
        assert len(probe.of_type("fgc.retention.deleted.v1")) == 1
        disk["free"] = -10_000  # a disk that stays full: everything goes, then an error, once
        err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "output.disk_full", timeout=20)
        assert "no catalogued image is left" in err[0].data["message"]
        order = [m.data["capture_id"] for m in probe.wait_type("fgc.retention.deleted.v1", count=4)]
        assert order == ["c0", "c1", "c2", "c3"]  # oldest first (one topic: MQTT keeps its order)
        time.sleep(0.6)  # under test: the disk-full error is not repeated in the next passes
        assert len([m for m in probe.of_type("fgc.error.v1") if m.data["code"] == "output.disk_full"]) == 1
    finally:
        r.stop()


def test_telemetry_older_than_its_days_is_pruned_and_captures_are_kept(rig_config):
    cfg = load_config("recorder", RecorderSettings, rig_config(recorder={"retention": {"rows_per_step": 100}}))
    r = Recorder(cfg)
    r.store.open()
    old = unix_ms() - 8 * DAY
    tel = {"yaw": {"state": "idle", "counts": 0, "degrees": 0.0, "flags": 1, "standstill": True, "fault": False},
           "received_unix_ms": 1}  # fmt: skip
    batch = []
    for i in range(250):
        env = make_envelope("fgc/rig1/motor_gateway", "fgc.motor.telemetry.v1", tel, i + 1, time_ms=old + i)
        batch.append((None, Received("fgc/rig1/motor/telemetry", raw(env), False, old + i)))
    trig = {"capture_id": "k1", "unix_ms": old, "yaw_deg": 0.0, "pitch_deg": 0.0}
    env = make_envelope("fgc/rig1/scheduler", "fgc.camera.trigger.v1", trig, 1, time_ms=old)
    batch.append((None, Received("fgc/rig1/camera/cmd/trigger", raw(env), False, old)))
    r._flush_until_done(batch)
    assert r.store.count() == 251
    steps = 0
    while r.retention.step_events(unix_ms()):
        steps += 1
    assert steps == 3 and r.store.count() == 1  # 100 rows a step: ingestion never waits long
    assert r.store.conn.execute("SELECT type FROM events").fetchone()[0] == "fgc.camera.trigger.v1"
    r.store.close()
