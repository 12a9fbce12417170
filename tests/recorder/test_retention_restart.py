"""Fault: an image retention cannot delete (immutable: not even root may unlink it). The recorder process says
which file, and keeps storing events across real restarts, SIGKILL and SIGTERM, instead of exiting at the
next start (before: the row stayed `deleting`, the next start re-raised, exit 1, a start limit, FATAL)."""

from __future__ import annotations

import json
import time

import pytest

from fgc_common.clock import unix_ms
from tests.harness.wait import wait_until

from .helpers import CMD_TOPIC, cmd, db_count, envelope, raw
from .test_reconcile import sidecar
from .test_retention_bounds import immutable

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

DAY = 86_400_000


def online_since(probe, t: float):
    return probe.wait_type(
        "fgc.service.status.v1",
        where=lambda m: m.at >= t and m.topic == "fgc/rig1/recorder/status" and m.data["state"] == "online",
        timeout=30,
    )


def test_an_undeletable_image_is_named_and_the_recorder_keeps_storing_across_restarts(
    rig_config, stack, probe, tmp_path
):
    data = tmp_path / "data"
    now = unix_ms()
    sidecar(data, "old", "cam0", now - 3 * DAY, b"old pixels")
    sidecar(data, "new", "cam0", now, b"new pixels")
    stuck = data / "cam0" / f"{now - 3 * DAY}.jxl"
    cfg = rig_config(recorder={"retention": {"image_max_age_days": 1.0, "check_s": 0.2}, "reconcile_s": 0.5})
    db = cfg.parent / "run" / "events.sqlite"
    s = stack(cfg)
    sent = 0

    def store_one_more() -> None:
        nonlocal sent
        sent += 1
        probe.send_raw(CMD_TOPIC, raw(envelope("fgc.motor.cmd.v1", cmd(sent), sent)))
        wait_until(
            lambda: db_count(db, "SELECT count(*) FROM events WHERE source = 'fgc/rig1/tester'") == sent,
            30,
            f"event {sent} stored",
        )

    def failures() -> list[str]:
        return [m.data["message"] for m in probe.of_type("fgc.error.v1") if m.data["code"] == "retention.delete_failed"]

    immutable(stuck)
    try:
        t = time.monotonic()
        s.start("recorder")
        online_since(probe, t)
        wait_until(lambda: len(failures()) >= 1, 30, "the first retention.delete_failed")
        assert str(stuck) in failures()[0]
        store_one_more()
        for restart in (s.kill, s.stop):  # a crash, then an orderly stop: each start tries the file again
            restart("recorder")
            seen = len(failures())
            t = time.monotonic()
            s.start("recorder")
            online_since(probe, t)
            wait_until(lambda n=seen: len(failures()) > n, 30, "the file named again after the restart")
            assert str(stuck) in failures()[-1]
            store_one_more()
            assert s.alive("recorder")
        assert stuck.exists()
        conn_states = db_count(db, "SELECT count(*) FROM files WHERE state = 'undeletable'")
        assert conn_states == 1
        deleted = [m.data["capture_id"] for m in probe.of_type("fgc.retention.deleted.v1")]
        assert deleted == []  # never announced as gone
    finally:
        immutable(stuck, on=False)
    assert "Traceback" not in s.log("recorder")
    assert json.loads(stuck.with_suffix(".json").read_text())["data"]["capture_id"] == "old"
