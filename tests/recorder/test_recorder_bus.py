"""The recorder against a real Mosquitto: a restart resumes its persistent session and its gap state;
a bad config or database stops it at start. The shell's behaviour (stored once, rejects kept, gaps,
acks after commit, a full disk) is in test_shell.py on the FakeBus; SIGKILL in test_recorder_crash.py."""

from __future__ import annotations

import pytest

from fgc_common.config import load_config
from recorder.config import RecorderSettings
from recorder.service import Recorder
from tests.harness.wait import wait_until

from .helpers import CMD_TOPIC, cmd, db_count, envelope, raw

pytestmark = pytest.mark.integration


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


def test_bad_config_and_a_file_that_is_not_a_database_fail_at_start_with_a_clear_message(rig_config, tmp_path):
    import subprocess
    import sys

    from tests.harness.broker import REPO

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
