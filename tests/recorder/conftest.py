"""Recorder test fixtures: a recorder that has stored a small mixed stream, a second real broker."""

from __future__ import annotations

import pytest

from fgc_common import access
from fgc_common.config import load_config
from recorder import query
from recorder.config import RecorderSettings
from recorder.service import Recorder
from tests.harness.broker import Broker
from tests.harness.wait import wait_until

from .helpers import CMD_TOPIC, TRIGGER_TOPIC, cmd, envelope, frame, raw, stored, trigger


@pytest.fixture
def recorded(rig_config, probe):
    """A recorder on the test broker that has stored a small mixed stream; yields (db path, envelopes)."""
    cfg = load_config("recorder", RecorderSettings, rig_config())
    r = Recorder(cfg)
    r.start()
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/recorder/status")
    sent = []
    for i in range(1, 21):
        sent.append((CMD_TOPIC, envelope("fgc.motor.cmd.v1", cmd(i), i, time_ms=1_700_000_000_000 + i * 100)))
    sent.append((TRIGGER_TOPIC, envelope("fgc.camera.trigger.v1", trigger("capA"), 21, time_ms=1_700_000_003_000)))
    sent.append(
        (
            "fgc/rig1/camera/cam0/frame",
            envelope("fgc.camera.frame.v1", frame("capA", "cam0"), 22, time_ms=1_700_000_003_100),
        )
    )
    sent.append(
        (
            "fgc/rig1/image/cam0/stored",
            envelope("fgc.image.stored.v1", stored("capA", "cam0"), 23, time_ms=1_700_000_003_200),
        )
    )
    for topic, env in sent:
        probe.send_raw(topic, raw(env))
    wait_until(
        lambda: query.count_events(query.connect(r.store.path), source="fgc/rig1/tester") == len(sent),
        what="the stream to be stored",
    )
    yield r.store.path, [e for _, e in sent]
    r.stop()


@pytest.fixture
def broker2(tmp_path):
    # a second broker whose [mosquitto] replay_topics grants the replay user the rig topics on purpose
    b = Broker(tmp_path / "mosquitto2", users={"replay": access.replay_role(("replay/#", "fgc/+/#"))}).start()
    yield b
    b.stop()
