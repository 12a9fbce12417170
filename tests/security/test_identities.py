"""Scaled services get distinct broker identities: two encoder-worker replicas from one config log in
as two users, and a killed replica's identity goes to its restart. Shipped configs provision valid users."""

from __future__ import annotations

from pathlib import Path

import pytest

from fgc_common.config import load_config
from fgc_common.provision import MosquittoSettings

pytestmark = pytest.mark.integration

CONFIG = Path(__file__).resolve().parents[2] / "config"


def online(probe, user: str, pid: int):
    return probe.wait_type(
        "fgc.service.status.v1",
        timeout=20,
        where=lambda m: m.topic == f"fgc/rig1/{user}/status" and m.data["state"] == "online" and m.data["pid"] == pid,
    )


@pytest.mark.timeout(90)
def test_two_replicas_of_one_config_are_two_users_and_a_restart_takes_its_identity_back(
    broker, probe, rig_config, stack
):
    import sys

    cfg = rig_config(encoder_worker={"instance": ""})  # what compose's --scale gives every replica
    s = stack(cfg)
    cmd = [sys.executable, "-m", "encoder_worker", "--config", str(cfg)]
    a = s.start("worker_a", command=cmd)
    online(probe, "encoder_worker_0", a.pid)
    b = s.start("worker_b", command=cmd)
    online(probe, "encoder_worker_1", b.pid)
    broker.assert_logged_in("encoder_worker_0", "encoder_worker_1")
    assert s.alive("worker_a") and s.alive("worker_b")  # neither took the other's session over
    s.kill("worker_a")  # SIGKILL: its lock goes with it
    probe.wait_type(
        "fgc.service.status.v1",
        where=lambda m: m.topic.endswith("/encoder_worker_0/status") and m.data["state"] == "offline",
    )
    c = s.start("worker_c", command=cmd)
    online(probe, "encoder_worker_0", c.pid)  # the free identity, and with it worker_a's persistent session
    assert "session present: True" in s.log("worker_c")
    assert "Traceback" not in s.log("worker_b") + s.log("worker_c")


@pytest.mark.parametrize("name", ["sim.toml", "rig.example.toml"])
def test_the_shipped_configs_provision_valid_users(name):
    cfg = load_config("mosquitto", MosquittoSettings, CONFIG / name)
    users = cfg.service.rig_users()
    assert {"operator", "viewer", "replay", "scheduler", "encoder_worker_0"} <= set(users)
    if name == "rig.example.toml":
        assert users["alice"].name == "operator" and cfg.service.require_certificate
