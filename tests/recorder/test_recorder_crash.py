"""Fault: the recorder SIGKILLed for 20 s while events keep coming; after a restart none is missing or doubled."""

from __future__ import annotations

import threading
import time

import pytest

from tests.harness.wait import wait_stable, wait_until

from .helpers import CMD_TOPIC, cmd, db_count, envelope, raw, stored_ids

pytestmark = pytest.mark.integration

TESTER = "SELECT count(*) FROM events WHERE source='fgc/rig1/tester'"


class Publisher(threading.Thread):
    """Publishes QoS 1 events in bursts (so the recorder always has some in hand), remembering every id."""

    def __init__(self, probe, burst: int = 250, pause_s: float = 0.5):
        super().__init__(daemon=True)
        self.probe, self.burst, self.pause_s, self.ids = probe, burst, pause_s, []
        self.halt = threading.Event()
        self.kill_midburst = None  # a callable run once, halfway through the next burst

    def run(self) -> None:
        seq = 0
        while not self.halt.is_set():
            infos = []
            for i in range(self.burst):
                if i == self.burst // 2 and self.kill_midburst is not None:
                    self.kill_midburst()
                    self.kill_midburst = None
                seq += 1
                env = envelope("fgc.motor.cmd.v1", cmd(seq), seq)
                infos.append(self.probe.publish_nowait(CMD_TOPIC, raw(env), qos=1))
                self.ids.append(env["id"])
            for info in infos:
                info.wait_for_publish(10)
            time.sleep(self.pause_s)  # under test: the load's shape (bursts), not a wait for anything


@pytest.mark.timeout(150)
def test_sigkill_for_20s_loses_and_doubles_nothing(rig_config, stack, probe):
    cfg = rig_config(recorder={"gap_grace_ms": 500})
    db = cfg.parent / "run" / "events.sqlite"
    s = stack(cfg)
    s.start("recorder")
    probe.wait_type(
        "fgc.service.status.v1",
        where=lambda m: m.topic == "fgc/rig1/recorder/status" and m.data["state"] == "online",
        timeout=20,
    )
    pub = Publisher(probe)
    pub.start()
    wait_until(lambda: db_count(db, TESTER) >= 1000, what="the recorder to store the first events")
    # kill while the recorder is in the middle of a burst: some messages received but not committed,
    # some committed but not acked yet
    killed = threading.Event()
    pub.kill_midburst = lambda: (s.kill("recorder"), killed.set())
    assert killed.wait(10)
    before = db_count(db, TESTER)
    time.sleep(20)  # the outage under test: events keep coming while the recorder is dead
    s.start("recorder")
    wait_until(lambda: db_count(db, TESTER) > before + 500, 30, "the restarted recorder storing again")
    pub.halt.set()
    pub.join(20)
    published = list(pub.ids)
    assert len(published) > before + 1000  # a good part of the stream was published while it was down
    wait_stable(lambda: db_count(db, TESTER), len(published))
    ids = stored_ids(db)
    missing = set(published) - set(ids)
    assert not missing, f"{len(missing)} of {len(published)} events lost"
    assert len(ids) == len(set(ids)) == len(published)
    assert set(ids) == set(published)
    assert ids == published  # one topic, one publisher: MQTT keeps the order, and so does the store
    assert db_count(db, "SELECT count(*) FROM gaps WHERE source='fgc/rig1/tester'") == 0
    assert "Traceback" not in s.log("recorder")
