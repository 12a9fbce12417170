"""Helpers for the gateway's integration tests: start sim + gateway, send commands, check contracts."""

from __future__ import annotations

import itertools

from fgc_common.schemas import store
from tests.harness.broker import free_port

CMD_TOPIC = "fgc/rig1/motor/cmd"
SOURCE = "fgc/rig1/motor_gateway"
_ids = itertools.count(1)


def transport_config(rig_config, transport: str, **extra):
    """A rig config for the sim + gateway over 'pty' or 'tcp'; returns (path, gateway port url)."""
    sim: dict = dict(extra.pop("motor_sim", {}))
    gw: dict = dict(extra.pop("motor_gateway", {}))
    if transport == "tcp":
        port = free_port()
        sim.update(tcp_port=port)
        gw.update(port=f"socket://127.0.0.1:{port}")
    gw.setdefault("reconnect_s", 0.3)
    path = rig_config(motor_sim=sim, motor_gateway=gw, **extra)
    return path


def send_cmd(probe, action: str, **fields) -> str:
    cid = f"t{next(_ids)}"
    probe.send(CMD_TOPIC, "fgc.motor.cmd.v1", {"command_id": cid, "action": action, **fields})
    return cid


def outcome(probe, cid: str, timeout: float = 10.0):
    """The accepted/rejected event for a command id."""
    return probe.wait_type("fgc.motor.event.v1", timeout=timeout, where=lambda m: m.data.get("command_id") == cid)[
        0
    ].data


def telemetry_at(probe, yaw: float, pitch: float, tol: float = 0.05, after: float = 0.0, timeout: float = 20.0):
    """Wait for telemetry with both axes standing still within tol degrees of (yaw, pitch)."""

    def ok(m):
        d = m.data
        return (
            m.at >= after
            and "pitch" in d
            and d["yaw"]["standstill"]
            and d["pitch"]["standstill"]
            and abs(d["yaw"]["degrees"] - yaw) <= tol
            and abs(d["pitch"]["degrees"] - pitch) <= tol
        )

    return probe.wait_type("fgc.motor.telemetry.v1", where=ok, timeout=timeout)[0].data


def link_events(probe, kind: str):
    return [m for m in probe.of_type("fgc.motor.event.v1") if m.data["kind"] == kind]


def assert_gateway_messages_valid(probe) -> int:
    """Contract: every message the gateway published validates against its schema. Returns the count."""
    schemas = store()
    n = 0
    for m in list(probe.messages):
        try:
            env = m.json
        except ValueError:
            continue  # garbage a test sent on purpose
        if isinstance(env, dict) and env.get("source") == SOURCE:
            schemas.validate_event(env)
            n += 1
    assert n > 0, "the gateway published nothing"
    return n
