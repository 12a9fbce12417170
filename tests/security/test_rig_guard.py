"""The rig under access control: forged commands are dropped by the broker and change nothing; the
operator's CLI steers it; every Python service logs in as its own user (the C++ camera-service is
checked in tests/e2e). motor_sim (real pty), motor_gateway, scheduler, recorder, encoder_worker run as
real processes against a real Mosquitto with the generated password file and ACL."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.harness.broker import REPO

from .helpers import NOT_AUTHORIZED, envelope_bytes, login

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

RIG = "fgc/rig1"
# point at heading 0 and stay there: every cycle commands the position it already has
SCHED = {
    "control_code": 1,
    "target_hdg": 0.0,
    "interval_s": 0.5,
    "settle_ms": 0,
    "restore_wait_s": 0.5,
    "trigger_timeout_s": 0.5,
    "move_timeout_s": 20.0,
}


def yaw(m) -> float:
    return m.data["yaw"]["degrees"]


def fgc_cli(cfg, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fgc_cli", *args, "--config", str(cfg)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_forged_commands_are_dropped_and_the_operator_steers_the_rig(broker, probe, rig_config, stack):
    cfg = rig_config(scheduler=SCHED)
    s = stack(cfg)
    for name in ("recorder", "encoder_worker", "motor_sim", "motor_gateway", "scheduler"):
        s.start(name)
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "accepted", timeout=30)
    still = probe.wait_type("fgc.motor.telemetry.v1", where=lambda m: m.data["yaw"]["standstill"], timeout=15)[-1]
    assert abs(yaw(still)) < 0.1

    forged = []
    for user in ("camera_service", "viewer"):
        c = login(broker, user)
        move = {"command_id": f"forged-{user}", "action": "move", "yaw_deg": 90.0, "pitch_deg": 10.0}
        rc = c.publish(f"{RIG}/motor/cmd", envelope_bytes(f"{RIG}/scheduler", "fgc.motor.cmd.v1", move))
        assert rc == NOT_AUTHORIZED, f"{user} may not command the motors"
        req = {"control_code": 1, "target_hdg": 90.0, "correlation_id": f"forged-{user}"}
        rc = c.publish(f"{RIG}/control/set", envelope_bytes(f"{RIG}/{user}", "fgc.control.set.v1", req))
        assert rc == NOT_AUTHORIZED, f"{user} may not steer the scheduler"
        forged.append(f"forged-{user}")
        c.close()
    since_forged = len(probe.messages)
    # a trace (make trace logs in as viewer) keeps running while the operator steers: two users, two sessions
    trace = login(broker, "viewer")
    trace.subscribe("fgc/#")
    # the gimbal's telemetry for a while after the forged move: had it run, the yaw would leave 0 here
    probe.wait_for(
        lambda msgs: sum(m.type == "fgc.motor.telemetry.v1" for m in msgs[since_forged:]) >= 10,
        15,
        "ten telemetry samples after the forged commands",
    )
    before_operator = len(probe.messages)

    res = fgc_cli(cfg, "control", "point", "135")
    assert res.returncode == 0, res.stderr
    answer = json.loads(res.stdout)
    assert answer["accepted"] is True and answer["applied"]["target_hdg"] == 135.0
    probe.wait_type(
        "fgc.motor.telemetry.v1", where=lambda m: abs(yaw(m) - 135.0) < 0.1 and m.data["yaw"]["standstill"], timeout=30
    )
    # the forged requests reached the broker before the operator's, on the same topics: had the broker
    # let them through, the gateway and the scheduler would have answered them first
    events = [m.data.get("command_id") for m in probe.of_type("fgc.motor.event.v1")]
    results = [m.data["correlation_id"] for m in probe.of_type("fgc.control.result.v1")]
    assert not set(forged) & (set(events) | set(results))
    assert answer["correlation_id"] in results
    assert trace.disconnects == [] and "fgc/rig1/control/result" in trace.topics()
    trace.close()
    # and until the operator's request the gimbal stood at 0: the forged move to 90 never ran
    between = [m for m in probe.messages[since_forged:before_operator] if m.type == "fgc.motor.telemetry.v1"]
    assert len(between) >= 10 and all(abs(yaw(m)) < 0.1 for m in between), [yaw(m) for m in between]
    after = [m for m in probe.messages[before_operator:] if m.type == "fgc.motor.telemetry.v1"]
    assert all(-0.1 < yaw(m) <= 135.0 + 1.0 for m in after)  # straight to 135, never to 90 first

    # every Python service logged in as its own user; nothing anonymous, nothing refused
    broker.assert_logged_in("motor_gateway", "scheduler", "recorder", "encoder_worker_0", "operator")
    assert "broker user scheduler (password from" in s.log("scheduler")


def test_a_viewer_cannot_rewrite_the_schedulers_retained_state(broker, probe, rig_config, stack):
    """The scheduler trusts its retained state by topic: only its own user can write there."""
    s = stack(rig_config(scheduler={**SCHED, "control_code": 0, "active": False}))
    s.start("scheduler")
    own = probe.wait_type("fgc.scheduler.state.v1", where=lambda m: not m.retained, timeout=20)[-1]
    c = login(broker, "operator")
    fake = {**own.data, "grid_index": 7, "interval_s": 99.0}
    rc = c.publish(
        f"{RIG}/scheduler/state", envelope_bytes(f"{RIG}/scheduler", "fgc.scheduler.state.v1", fake), retain=True
    )
    c.close()
    assert rc == NOT_AUTHORIZED
    s.stop("scheduler")
    probe.messages.clear()
    s.start("scheduler")
    st = probe.wait_type("fgc.scheduler.state.v1", where=lambda m: not m.retained, timeout=20)[-1]
    assert "resumed from retained state" in s.log("scheduler")
    assert (st.data["interval_s"], st.data["grid_index"]) == (own.data["interval_s"], own.data["grid_index"])
