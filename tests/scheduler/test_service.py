"""The scheduler process against a real Mosquitto: messages in from the probe, exact publishes out."""

from __future__ import annotations

import json

import pytest

from fgc_common.envelope import make_envelope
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


def test_capture_waits_for_frames_from_online_cameras_and_times_out_naming_the_missing(
    broker, probe, stack, rig_config
):
    for label in ("cam0", "cam1"):  # retained status, as the camera-service publishes it
        env = make_envelope(f"{RIG}/camera_service", "fgc.camera.status.v1", {"label": label, "online": True}, 1)
        probe.send_raw(f"{RIG}/camera/{label}/status", json.dumps(env), retain=True)
    start(stack, rig_config, probe, trigger_timeout_s=1.5)
    move_and_settle(probe, 0.0)
    trig = probe.wait_type("fgc.camera.trigger.v1")[0].data
    probe.send(
        f"{RIG}/camera/cam0/frame",
        "fgc.camera.frame.v1",
        {
            "capture_id": trig["capture_id"],
            "label": "cam0",
            "spool_path": "/tmp/x",
            "width": 4,
            "height": 4,
            "pixel_format": "Mono8",
            "unix_ms": trig["unix_ms"],
            "yaw_deg": 0.0,
            "pitch_deg": 0.0,
            "frame_id": 1,
        },
    )
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "scheduler.trigger_timeout")[0]
    assert "cam1" in err.data["message"] and "cam0" not in err.data["message"]
    assert err.data["capture_id"] == trig["capture_id"]
    st = probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.data["grid_index"] == 1)[0]
    assert st.data["phase"] == "idle" and st.data["last_error"].startswith("scheduler.trigger_timeout")


def test_camera_service_going_offline_releases_a_waiting_capture(broker, probe, stack, rig_config):
    env = make_envelope(f"{RIG}/camera_service", "fgc.camera.status.v1", {"label": "cam0", "online": True}, 1)
    probe.send_raw(f"{RIG}/camera/cam0/status", json.dumps(env), retain=True)
    start(stack, rig_config, probe, trigger_timeout_s=60.0)
    move_and_settle(probe, 0.0)
    trig = probe.wait_type("fgc.camera.trigger.v1")[0].data
    # the camera-service dies: its last will is the only thing the broker publishes for it
    will = make_envelope(
        f"{RIG}/camera_service",
        "fgc.service.status.v1",
        {"service": "camera_service", "state": "offline", "version": "0"},
        0,
    )
    probe.send_raw(f"{RIG}/camera_service/status", json.dumps(will), retain=True)
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "scheduler.camera_lost")[0]
    assert err.data["capture_id"] == trig["capture_id"]
    st = probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.data["grid_index"] == 1)[0]
    assert st.data["last_capture"]["capture_id"] == trig["capture_id"]


def test_control_requests_are_answered_and_bad_input_is_rejected_without_a_state_change(
    broker, probe, stack, rig_config
):
    s = start(stack, rig_config, probe, active=False)
    topic = f"{RIG}/control/set"
    n_states = len(ours(probe, "fgc.scheduler.state.v1"))
    ok = probe.send(topic, "fgc.control.set.v1", {"interval_s": 5.0, "correlation_id": "op-1"})
    res = probe.wait_type("fgc.control.result.v1")[0]
    assert res.data == {
        "correlation_id": "op-1",
        "request_id": ok["id"],
        "accepted": True,
        "applied": {"interval_s": 5.0},
    }
    probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.data["interval_s"] == 5.0)
    n_states = len(ours(probe, "fgc.scheduler.state.v1"))

    probe.send_raw(topic, b"{not json")
    probe.send_raw(topic, b'{"specversion": "1.0", "data": {"target_hdg": NaN}}')
    probe.send_raw(topic, b"x" * (64 * 1024 + 1))
    bad_code = probe.send(topic, "fgc.control.set.v1", {"control_code": 5, "correlation_id": "op-2"})
    bad_hdg = probe.send(topic, "fgc.control.set.v1", {"control_code": 1, "target_hdg": 400.0})
    probe.send(topic, "fgc.control.set.v1", {"correlation_id": "op-4"})
    errors = probe.wait_type("fgc.error.v1", count=5)
    assert [e.data["code"] for e in errors] == [
        "input.malformed_json",
        "input.malformed_json",
        "input.too_large",
        "input.invalid_data",
        "input.invalid_data",
    ]
    assert all(e.data["service"] == "scheduler" and e.data["topic"] == topic for e in errors)
    assert "control_code" in errors[3].data["message"] and "target_hdg" in errors[4].data["message"]
    results = probe.wait_type("fgc.control.result.v1", count=4)[1:]
    assert [(r.data["correlation_id"], r.data["accepted"]) for r in results] == [
        ("op-2", False),
        (bad_hdg["id"], False),
        ("op-4", False),
    ]
    assert results[0].data["request_id"] == bad_code["id"] and "empty request" in results[2].data["reason"]
    # the semantically bad request got no fgc.error from the bus, only its rejected result
    assert len(probe.of_type("fgc.error.v1")) == 5
    probe.send(topic, "fgc.control.set.v1", {"active": True, "correlation_id": "op-5"})
    probe.wait_type("fgc.control.result.v1", count=5)
    probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.data["active"] is True)
    states = ours(probe, "fgc.scheduler.state.v1")[n_states:]
    assert [s.data["active"] for s in states] == [True]  # only the good request changed the state
    assert states[0].data["interval_s"] == 5.0 and states[0].data["control_code"] == 0
    assert "Traceback" not in s.log("scheduler")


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


def test_move_timeout_and_rejection_over_the_bus(broker, probe, stack, rig_config):
    start(stack, rig_config, probe, move_timeout_s=1.0)
    telemetry(probe, 5.0, still=False)
    first = probe.wait_type("fgc.motor.cmd.v1")[0].data
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "scheduler.move_timeout")[0]
    assert first["command_id"] in err.data["message"]
    cmds = probe.wait_type("fgc.motor.cmd.v1", count=3)
    assert cmds[1].data["action"] == "stop"
    second = cmds[2].data
    assert (second["action"], second["yaw_deg"]) == ("move", 10.0)  # waypoint 0 skipped
    probe.send(
        f"{RIG}/motor/event",
        "fgc.motor.event.v1",
        {"kind": "rejected", "command_id": second["command_id"], "reason": "pitch outside limits"},
    )
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "scheduler.move_rejected")[0]
    assert "pitch outside limits" in err.data["message"]
    third = probe.wait_type("fgc.motor.cmd.v1", count=4)[3].data
    assert (third["action"], third["yaw_deg"]) == ("move", 20.0)


def test_bad_input_on_the_other_topics_is_an_error_and_changes_nothing(broker, probe, stack, rig_config):
    env = make_envelope("fgc/rig1/scheduler", "fgc.scheduler.state.v1", {"phase": "nonsense"}, 1)
    probe.send_raw(f"{RIG}/scheduler/state", json.dumps(env), retain=True)  # a corrupt retained state
    s = start(stack, rig_config, probe)
    err = probe.wait_type("fgc.error.v1")[0].data
    assert (err["code"], err["topic"]) == ("input.invalid_data", f"{RIG}/scheduler/state")
    st = probe.wait_for(
        lambda _: ours(probe, "fgc.scheduler.state.v1", exclude=frozenset({env["id"]})),
        what="the scheduler's own state",
    )[-1].data
    assert (st["phase"], st["grid_index"], st["interval_s"]) == ("idle", 0, FAST["interval_s"])  # from config
    probe.messages.clear()
    n_states = len(ours(probe, "fgc.scheduler.state.v1"))
    probe.send(f"{RIG}/motor/telemetry", "fgc.motor.telemetry.v1", {"received_unix_ms": 1})  # no yaw
    probe.send_raw(f"{RIG}/motor/event", b'{"kind": "accepted"')
    probe.send(f"{RIG}/camera/cam0/frame", "fgc.camera.frame.v1", {"capture_id": "bad id!", "label": "cam0"})
    probe.send(f"{RIG}/camera/cam0/status", "fgc.camera.status.v1", {"label": "cam0", "online": "yes"})
    errors = probe.wait_type("fgc.error.v1", count=4)
    assert sorted(e.data["code"] for e in errors) == ["input.invalid_data"] * 3 + ["input.malformed_json"]
    assert {e.data["topic"] for e in errors} == {
        f"{RIG}/motor/telemetry",
        f"{RIG}/motor/event",
        f"{RIG}/camera/cam0/frame",
        f"{RIG}/camera/cam0/status",
    }
    # still alive and unchanged: a valid request is answered, no state was published for the bad input
    probe.send(f"{RIG}/control/set", "fgc.control.set.v1", {"active": True})
    probe.wait_type("fgc.control.result.v1")
    assert len(ours(probe, "fgc.scheduler.state.v1")) == n_states
    assert s.alive("scheduler") and "Traceback" not in s.log("scheduler")


def test_a_retained_control_request_is_never_applied_on_reconnect(broker, probe, stack, rig_config):
    # an operator published a pause with -r: it must not pause a scheduler that (re)connects later
    env = make_envelope(f"{RIG}/operator", "fgc.control.set.v1", {"active": False, "correlation_id": "stale-1"}, 1)
    probe.send_raw(f"{RIG}/control/set", json.dumps(env), retain=True)
    s = start(stack, rig_config, probe)
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "input.retained_copy")[0]
    assert err.data["service"] == "scheduler" and err.data["topic"] == f"{RIG}/control/set"
    telemetry(probe, 5.0, still=False)
    probe.wait_type("fgc.motor.cmd.v1")  # still active: it moves
    assert not probe.of_type("fgc.control.result.v1")  # a stale copy gets no answer either
    assert all(m.data["active"] for m in ours(probe, "fgc.scheduler.state.v1"))
    probe.send_raw(f"{RIG}/control/set", b"", retain=True)
    assert s.alive("scheduler")


def test_a_camera_reporting_a_full_spool_holds_capture_until_it_clears(broker, probe, stack, rig_config):
    def status(full: bool) -> None:
        data = {"label": "cam0", "online": True, "spool_full": full}
        env = make_envelope(f"{RIG}/camera_service", "fgc.camera.status.v1", data, 1)
        probe.send_raw(f"{RIG}/camera/cam0/status", json.dumps(env), retain=True)

    status(True)
    start(stack, rig_config, probe)
    telemetry(probe, 5.0, still=False)
    held = probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.data["phase"] == "held")[0].data
    assert held["hold"] == ["cam0: spool full"]
    err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "scheduler.held")[0]
    assert "cam0: spool full" in err.data["message"]
    telemetry(probe, 5.0)
    assert not probe.of_type("fgc.motor.cmd.v1")
    status(False)
    telemetry(probe, 5.0)
    probe.wait_type("fgc.motor.cmd.v1")
    probe.wait_type("fgc.scheduler.state.v1", where=lambda m: m.data["phase"] == "moving" and m.data["hold"] is None)
    probe.send_raw(f"{RIG}/camera/cam0/status", b"", retain=True)
