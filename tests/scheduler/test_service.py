"""The scheduler as a real process against a real Mosquitto: what only a broker and the process show
(its worker thread and real timers, the retained state across a restart). Everything else about the
shell, bad input and error replies included, is in test_shell.py on the FakeBus."""

from __future__ import annotations

import pytest

from fgc_common.schemas import store

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

RIG = "fgc/rig1"
SRC = "fgc/rig1/scheduler"
FAST = {
    "interval_s": 0.3,
    "settle_ms": 0,
    "restore_wait_s": 0.5,
    "move_timeout_s": 20.0,
    "trigger_timeout_s": 20.0,
    "grid": {"yaw_deg": [0.0, 10.0, 20.0], "pitch_deg": [0.0]},
}


def axis(deg: float, still: bool) -> dict:
    return {
        "state": "idle" if still else "moving",
        "counts": round(deg * 100),
        "degrees": deg,
        "flags": 0,
        "standstill": still,
        "fault": False,
    }


def telemetry(probe, yaw: float, pitch: float = 0.0, still: bool = True) -> None:
    probe.send(
        f"{RIG}/motor/telemetry",
        "fgc.motor.telemetry.v1",
        {"yaw": axis(yaw, still), "pitch": axis(pitch, still), "received_unix_ms": 1},
        qos=0,
    )


def ours(probe, event_type: str | None = None, exclude: frozenset[str] = frozenset()) -> list:
    """Everything the scheduler published (except its service status), validated against the schemas;
    `exclude`: envelope ids the test forged in the scheduler's name."""
    out = []
    for m in list(probe.messages):
        try:
            env = m.json
        except ValueError:
            continue  # the malformed input a test sent
        if (
            not isinstance(env, dict)
            or env.get("source") != SRC
            or env["type"] == "fgc.service.status.v1"
            or env.get("id") in exclude
        ):
            continue
        store().validate_event(env)  # contract: every scheduler publish is schema-valid
        if event_type is None or env["type"] == event_type:
            out.append(m)
    return out


def move_and_settle(probe, yaw: float, n: int = 1) -> None:
    """First telemetry (the move goes out), then telemetry still at yaw (the trigger goes out)."""
    telemetry(probe, yaw)
    probe.wait_type("fgc.motor.cmd.v1", count=n)
    telemetry(probe, yaw)


def start(stack, rig_config, probe, **overrides):
    cfg = rig_config(scheduler={**FAST, **overrides})
    s = stack(cfg)
    s.start("scheduler")
    probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.json["source"] == SRC, timeout=15)
    return s


def test_cycle_without_cameras_move_settle_trigger_advance(broker, probe, stack, rig_config):
    start(stack, rig_config, probe)
    first = ours(probe)
    assert [m.type for m in first] == ["fgc.scheduler.state.v1"] and first[0].retained is False
    assert first[0].data["phase"] == "idle" and first[0].data["grid_index"] == 0
    telemetry(probe, 5.0, still=False)
    cmd = probe.wait_type("fgc.motor.cmd.v1")[0]
    assert cmd.data == {"command_id": cmd.data["command_id"], "action": "move", "yaw_deg": 0.0, "pitch_deg": 0.0}
    telemetry(probe, 0.01)
    trig = probe.wait_type("fgc.camera.trigger.v1")[0].data
    assert (trig["yaw_deg"], trig["pitch_deg"], trig["yaw_counts"], trig["grid_index"]) == (0.01, 0.0, 1, 0)
    # no camera known online: taken at once; after the interval the next waypoint
    cmd2 = probe.wait_type("fgc.motor.cmd.v1", count=2)[1]
    assert cmd2.data["yaw_deg"] == 10.0
    probe.wait_for(lambda _: len(ours(probe, "fgc.scheduler.state.v1")) >= 4, what="4 states")
    states = [m.data for m in ours(probe, "fgc.scheduler.state.v1")]
    assert [s["phase"] for s in states] == ["idle", "moving", "idle", "moving"]
    assert states[2]["grid_index"] == 1 and states[2]["last_capture"]["capture_id"] == trig["capture_id"]
    assert [m.type for m in ours(probe)] == [
        "fgc.scheduler.state.v1",
        "fgc.motor.cmd.v1",
        "fgc.scheduler.state.v1",
        "fgc.camera.trigger.v1",
        "fgc.scheduler.state.v1",
        "fgc.motor.cmd.v1",
        "fgc.scheduler.state.v1",
    ]


def test_restart_resumes_from_the_retained_state(broker, probe, stack, rig_config):
    s = start(stack, rig_config, probe)
    topic = f"{RIG}/control/set"
    move_and_settle(probe, 0.0)
    probe.wait_type("fgc.camera.trigger.v1")
    probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.data["grid_index"] == 1)
    probe.send(topic, "fgc.control.set.v1", {"interval_s": 30.0})  # long enough that it stays at index 1
    probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.data["interval_s"] == 30.0)
    s.stop("scheduler")
    probe.messages.clear()
    s.start("scheduler")
    st = probe.wait_type(
        "fgc.scheduler.state.v1", where=lambda m: not m.retained and m.json["source"] == SRC, timeout=15
    )[0]
    assert (st.data["grid_index"], st.data["interval_s"]) == (1, 30.0)
    assert "resumed from retained state" in s.log("scheduler")
    telemetry(probe, 3.0)
    cmd = probe.wait_type("fgc.motor.cmd.v1")[0]
    assert cmd.data["yaw_deg"] == 10.0  # waypoint 1: the retained index
