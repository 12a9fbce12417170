"""motor-gateway <-> motor-sim as real processes over a real pty and TCP, against a real Mosquitto.

The shell's own behaviour (exact events, bad bus input, retained commands, garbage from the firmware)
is in test_shell.py on the FakeBus."""

from __future__ import annotations

import time

import pytest

from tests.motor_gateway.helpers import (
    assert_gateway_messages_valid,
    link_events,
    outcome,
    send_cmd,
    telemetry_at,
    transport_config,
)

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


def start(stack_factory, cfg):
    stack = stack_factory(cfg)
    stack.start("motor_sim")
    stack.start("motor_gateway")
    return stack


@pytest.mark.parametrize("transport", ["pty", "tcp"])
def test_moves_reach_the_target_and_limits_are_enforced(transport, rig_config, stack, probe):
    s = start(stack, transport_config(rig_config, transport))
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_up", timeout=15)
    probe.wait_type("fgc.motor.telemetry.v1")

    cid = send_cmd(probe, "move", yaw_deg=30.0, pitch_deg=20.0)
    ev = outcome(probe, cid)
    assert ev["kind"] == "accepted" and ev["target_counts"] == {"yaw": 3000, "pitch": 2000}
    t = telemetry_at(probe, 30.0, 20.0)
    assert t["yaw"]["state"] == "idle" and t["yaw"]["counts"] == 3000

    # a heading past 180 wraps: 350 deg is -10 deg, reached the short way
    cid = send_cmd(probe, "move", yaw_deg=350.0, pitch_deg=-5.0)
    assert outcome(probe, cid)["target_counts"] == {"yaw": -1000, "pitch": -500}
    telemetry_at(probe, -10.0, -5.0)

    cid = send_cmd(probe, "move", yaw_deg=0.0, pitch_deg=95.0)
    ev = outcome(probe, cid)
    assert ev["kind"] == "rejected" and "pitch" in ev["reason"] and "outside limits" in ev["reason"]

    sent = time.monotonic()
    cid = send_cmd(probe, "home")
    assert outcome(probe, cid)["kind"] == "accepted"
    t = telemetry_at(probe, 0.0, 0.0, after=sent)
    assert t["yaw"]["homed"] and t["pitch"]["homed"]
    assert_gateway_messages_valid(probe)
    assert "Traceback" not in s.log("motor_gateway")


@pytest.mark.parametrize("transport", ["pty", "tcp"])
def test_sim_killed_and_restarted_link_down_then_up(transport, rig_config, stack, probe):
    s = start(stack, transport_config(rig_config, transport))
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_up", timeout=15)
    probe.wait_type("fgc.motor.telemetry.v1")

    s.kill("motor_sim")
    down = probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_down", timeout=10)
    assert down[0].data["reason"]
    cid = send_cmd(probe, "move", yaw_deg=10.0, pitch_deg=0.0)
    ev = outcome(probe, cid)
    assert ev["kind"] == "rejected" and ev["reason"] == "link down"

    restarted = time.monotonic()
    s.start("motor_sim")
    probe.wait_type("fgc.motor.event.v1", count=2, where=lambda m: m.data["kind"] == "link_up", timeout=15)
    probe.wait_type("fgc.motor.telemetry.v1", where=lambda m: m.at > restarted, timeout=10)
    cid = send_cmd(probe, "move", yaw_deg=10.0, pitch_deg=5.0)
    assert outcome(probe, cid)["kind"] == "accepted"
    telemetry_at(probe, 10.0, 5.0, after=restarted)
    assert len(link_events(probe, "link_down")) == 1
    assert_gateway_messages_valid(probe)


def test_fault_switch_reports_fault_and_refuses_moves(rig_config, stack, probe):
    import signal

    s = start(stack, transport_config(rig_config, "pty"))
    probe.wait_type("fgc.motor.telemetry.v1", timeout=15)
    s.signal("motor_sim", signal.SIGUSR1)
    fault = probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "fault")[0].data
    assert fault["axis"] == "yaw"
    probe.wait_type("fgc.motor.telemetry.v1", where=lambda m: m.data["yaw"]["state"] == "fault")
    cid = send_cmd(probe, "move", yaw_deg=5.0, pitch_deg=5.0)
    ev = outcome(probe, cid)
    assert ev["kind"] == "rejected" and ev["reason"] == "firmware: fault on yaw"
    s.signal("motor_sim", signal.SIGUSR1)
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "fault_cleared")
    cid = send_cmd(probe, "move", yaw_deg=5.0, pitch_deg=5.0)
    assert outcome(probe, cid)["kind"] == "accepted"
    assert_gateway_messages_valid(probe)


def test_broker_restart_the_gateway_resumes_by_itself(rig_config, stack, probe, broker):
    s = start(stack, transport_config(rig_config, "pty"))
    probe.wait_type("fgc.motor.telemetry.v1", timeout=15)
    broker.restart()
    restarted = time.monotonic()
    probe.wait_type("fgc.motor.telemetry.v1", where=lambda m: m.at > restarted, timeout=30)
    cid = send_cmd(probe, "move", yaw_deg=-20.0, pitch_deg=10.0)
    assert outcome(probe, cid)["kind"] == "accepted"
    telemetry_at(probe, -20.0, 10.0, after=restarted)
    assert s.alive("motor_gateway") and s.alive("motor_sim")
    assert not link_events(probe, "link_down")  # the serial link never noticed
