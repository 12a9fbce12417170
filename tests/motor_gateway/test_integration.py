"""motor-gateway <-> motor-sim as real processes over a real pty and TCP, against a real Mosquitto."""

from __future__ import annotations

import json
import time

import pytest

from fgc_common.envelope import make_envelope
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
    time.sleep(0.5)  # let telemetry already in flight drain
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


def test_bad_bus_input_is_an_error_event_and_nothing_moves(rig_config, stack, probe):
    start(stack, transport_config(rig_config, "pty"))
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_up", timeout=15)
    topic = "fgc/rig1/motor/cmd"
    probe.send_raw(topic, b"{not json")
    probe.send_raw(topic, b'{"command_id": "n", "action": "move", "yaw_deg": NaN, "pitch_deg": 0}')
    probe.send(topic, "fgc.motor.cmd.v1", {"command_id": "a", "action": "jump"})
    probe.send(topic, "fgc.motor.cmd.v1", {"command_id": "b", "action": "move", "yaw_deg": 10.0})
    probe.send(topic, "fgc.motor.cmd.v1", {"command_id": "c", "action": "move", "yaw_deg": "10", "pitch_deg": 0})
    probe.send(topic, "fgc.motor.telemetry.v1", {"yaw": {}, "received_unix_ms": 0})
    probe.send(
        topic,
        "fgc.motor.telemetry.v1",
        {
            "received_unix_ms": 0,
            "yaw": {"state": "idle", "counts": 0, "degrees": 0.0, "flags": 1, "standstill": True, "fault": False},
        },
    )
    # NaN inside an otherwise valid envelope
    env = probe.send(topic, "fgc.motor.cmd.v1", {"command_id": "d", "action": "stop"})
    raw = (
        b'{"specversion":"1.0","id":"x1","source":"fgc/rig1/test_probe","type":"fgc.motor.cmd.v1",'
        b'"time":"' + env["time"].encode() + b'","datacontenttype":"application/json",'
        b'"dataschema":"urn:fgc:schema:fgc.motor.cmd.v1","sequence":9,'
        b'"data":{"command_id":"e","action":"move","yaw_deg":NaN,"pitch_deg":1}}'
    )
    probe.send_raw(topic, raw)
    errors = probe.wait_type("fgc.error.v1", count=8, where=lambda m: m.data["service"] == "motor_gateway")
    codes = [e.data["code"] for e in errors]
    assert codes.count("input.malformed_json") == 3 and codes.count("input.invalid_data") == 4
    assert codes.count("input.unexpected_type") == 1
    assert outcome(probe, env["data"]["command_id"])["kind"] == "accepted"  # the valid stop still works
    time.sleep(0.5)
    events = probe.of_type("fgc.motor.event.v1")
    # a command whose id and action can still be read is answered at once, the rest only by fgc.error
    probe.wait_for(lambda _: all(outcome(probe, c)["kind"] == "rejected" for c in "bce"), what="b, c, e rejected")
    assert not [m for m in events if m.data.get("command_id") in {"n", "a"}]
    tele = probe.of_type("fgc.motor.telemetry.v1", topic="fgc/rig1/motor/telemetry")
    assert tele and all(m.data["yaw"]["counts"] == 0 and m.data["pitch"]["counts"] == 0 for m in tele)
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


def test_a_retained_command_is_never_executed_and_stop_reports_link_down(rig_config, stack, probe):
    # a stale command left retained on the broker must not move the rig when the gateway starts
    env = make_envelope(
        "fgc/rig1/test_probe",
        "fgc.motor.cmd.v1",
        {"command_id": "stale", "action": "move", "yaw_deg": 45.0, "pitch_deg": 10.0},
        1,
    )
    probe.send_raw("fgc/rig1/motor/cmd", json.dumps(env), retain=True)
    s = start(stack, transport_config(rig_config, "pty"))
    ev = probe.wait_type(
        "fgc.motor.event.v1",
        where=lambda m: m.data.get("command_id") == "stale" and m.data["kind"] == "rejected",
        timeout=15,
    )[0].data
    assert "retained" in ev["reason"]
    probe.wait_type("fgc.motor.telemetry.v1", count=10)
    assert all(m.data["yaw"]["counts"] == 0 for m in probe.of_type("fgc.motor.telemetry.v1"))
    probe.send_raw("fgc/rig1/motor/cmd", b"", retain=True)  # clear the retained message
    s.stop("motor_gateway")
    down = probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_down")[0].data
    assert down["reason"] == "gateway stopping"
    assert_gateway_messages_valid(probe)


def test_an_overflowing_value_is_rejected_at_once_and_an_expired_command_is_refused(rig_config, stack, probe):
    start(stack, transport_config(rig_config, "pty"))
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_up", timeout=15)
    env = make_envelope(
        "fgc/rig1/test_probe",
        "fgc.motor.cmd.v1",
        {"command_id": "big", "action": "move", "yaw_deg": 1, "pitch_deg": 0},
        1,
    )
    text = json.dumps(env).replace('"yaw_deg": 1', '"yaw_deg": ' + "9" * 40)
    probe.send_raw("fgc/rig1/motor/cmd", text)
    ev = outcome(probe, "big", timeout=5)
    assert ev["kind"] == "rejected" and "input.out_of_range" in ev["reason"]
    huge = send_cmd(probe, "move", yaw_deg=9.0e18, pitch_deg=0.0)  # fits int64, not a plausible angle
    assert outcome(probe, huge, timeout=5)["kind"] == "rejected"
    old = make_envelope(
        "fgc/rig1/test_probe",
        "fgc.motor.cmd.v1",
        {"command_id": "old", "action": "move", "yaw_deg": 30.0, "pitch_deg": 0.0},
        2,
        time_ms=int(time.time() * 1000) - 60_000,
    )
    probe.send_raw("fgc/rig1/motor/cmd", json.dumps(old))
    ev = outcome(probe, "old", timeout=5)
    assert ev["kind"] == "rejected" and "expired" in ev["reason"]
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "input.expired")
    assert err[0].data["service"] == "motor_gateway"
    time.sleep(0.5)
    assert all(abs(m.data["yaw"]["degrees"]) < 0.01 for m in probe.of_type("fgc.motor.telemetry.v1"))
