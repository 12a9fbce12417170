"""The pure scheduler core, driven message by message with an injected clock: exact outputs per input."""

from __future__ import annotations

import inspect

import pytest

import scheduler.core as core_mod
from scheduler.messages import (
    CameraStatus,
    Connected,
    ControlRequest,
    FrameArrived,
    MotorEvent,
    RestoreState,
    TimerFired,
)
from scheduler.transitions import TRANSITIONS, IllegalTransition, Phase, Trigger, next_phase

from .harness import UNIX0, Harness, errors, kinds, moves, pubs, tel

STATE, TRIG, MOTOR, RESULT = (
    "fgc.scheduler.state.v1",
    "fgc.camera.trigger.v1",
    "fgc.motor.cmd.v1",
    "fgc.control.result.v1",
)


def started(**cfg) -> Harness:
    """Booted from config, first telemetry at yaw 0 pitch 0 seen: the move to waypoint 0 is out."""
    h = Harness(**cfg)
    h.boot(telemetry=tel(5.0, 0.0))
    return h


def capture_waypoint(h: Harness, yaw: float, pitch: float = 0.0) -> list:
    return h.settle_at(yaw, pitch)


# ---- boot ------------------------------------------------------------------------------------------
def test_nothing_is_published_while_waiting_for_the_retained_state():
    h = Harness()
    assert h.feed(Connected()) == []
    assert h.core.next_deadline() == pytest.approx(h.t + 2.0)
    assert h.feed(tel(0.0), dt=1.0) == []  # telemetry is recorded, but no move, no state yet
    out = h.fire()  # no retained state came: start from config
    assert kinds(out) == ["motor:move", "state:moving"]
    assert moves(out)[0] == {"command_id": "id1", "action": "move", "yaw_deg": 0.0, "pitch_deg": 0.0}


def test_no_move_before_the_first_telemetry():
    h = Harness()
    h.feed(Connected())
    out = h.fire()
    assert kinds(out) == ["state:idle"]
    assert h.core.next_deadline() is None  # nothing to wake for: waiting for telemetry
    out = h.feed(tel(3.0))
    assert kinds(out) == ["motor:move", "state:moving"]


def test_restore_resumes_mode_index_direction_and_settings():
    h = Harness(grid={"yaw_deg": [0.0, 10.0, 20.0, 30.0], "pitch_deg": [0.0]})
    retained = {
        "control_code": 0,
        "active": True,
        "phase": "settling",
        "grid_index": 2,
        "grid_direction": -1,
        "grid_size": 4,
        "target_hdg": 45.0,
        "interval_s": 7.5,
        "captures_total": 12,
        "last_capture": {"capture_id": "c11", "unix_ms": 5, "yaw_deg": 30.0, "pitch_deg": 0.0},
    }
    h.feed(Connected())
    out = h.feed(RestoreState(retained))
    assert kinds(out) == ["state:idle"]  # restored at once, no need to wait out the 2 s
    st = pubs(out, STATE)[0]
    assert (st["grid_index"], st["grid_direction"], st["interval_s"], st["target_hdg"], st["captures_total"]) == (
        2,
        -1,
        7.5,
        45.0,
        12,
    )
    out = h.feed(tel(0.0))
    assert moves(out)[0]["yaw_deg"] == 20.0  # the retained index, not yet captured
    capture_waypoint(h, 20.0)
    assert h.core.grid_index == 1  # direction -1 kept
    assert h.core.next_deadline() == pytest.approx(h.t + 7.5)


def test_restore_of_code_1_points_at_the_retained_heading():
    h = Harness()
    h.feed(Connected())
    h.feed(
        RestoreState(
            {
                "control_code": 1,
                "active": True,
                "phase": "idle",
                "grid_index": 0,
                "grid_direction": 1,
                "grid_size": 3,
                "target_hdg": 270.0,
                "interval_s": 1.0,
            }
        )
    )
    out = h.feed(tel(0.0, 12.5))
    assert moves(out)[0] == {"command_id": "id1", "action": "move", "yaw_deg": -90.0, "pitch_deg": 12.5}


def test_restore_paused_makes_no_move():
    h = Harness()
    h.feed(Connected())
    h.feed(
        RestoreState(
            {
                "control_code": 0,
                "active": False,
                "phase": "idle",
                "grid_index": 1,
                "grid_direction": 1,
                "grid_size": 3,
                "target_hdg": None,
                "interval_s": 1.0,
            }
        )
    )
    assert moves(h.feed(tel(0.0))) == []
    assert h.core.next_deadline() is None


def test_restore_with_an_index_beyond_the_grid_starts_at_zero():
    h = Harness()
    h.feed(Connected())
    h.feed(
        RestoreState(
            {
                "control_code": 0,
                "active": True,
                "phase": "idle",
                "grid_index": 9,
                "grid_direction": -1,
                "grid_size": 10,
                "target_hdg": 0.0,
                "interval_s": 1.0,
            }
        )
    )
    assert (h.core.grid_index, h.core.grid_direction) == (0, 1)


def test_unusable_retained_state_is_an_error_and_config_is_used():
    h = Harness()
    h.feed(Connected())
    out = h.feed(
        RestoreState(
            {
                "control_code": 1,
                "active": True,
                "phase": "idle",
                "grid_index": 0,
                "grid_direction": 1,
                "grid_size": 3,
                "target_hdg": None,
                "interval_s": 1.0,
            }
        )
    )
    assert [e.code for e in errors(out)] == ["scheduler.bad_retained_state"]
    assert h.core.control_code == 0 and h.phase == "idle"


def test_retained_heading_the_limits_no_longer_reach_is_unusable_for_code_1():
    h = Harness(yaw_limits_deg=(-90.0, 90.0))
    h.feed(Connected())
    out = h.feed(
        RestoreState(
            {
                "control_code": 1,
                "active": True,
                "phase": "idle",
                "grid_index": 0,
                "grid_direction": 1,
                "grid_size": 3,
                "target_hdg": 180.0,
                "interval_s": 1.0,
            }
        )
    )
    assert [e.code for e in errors(out)] == ["scheduler.bad_retained_state"]
    assert moves(h.feed(tel(0.0)))[0]["yaw_deg"] == 0.0  # the grid from config, no crash


@pytest.mark.parametrize(
    "bad",
    [
        {"grid_index": True},
        {"grid_direction": 0},
        {"interval_s": float("nan")},
        {"control_code": 2},
        {"active": 1},
        {"grid_index": None},
    ],
)
def test_retained_state_with_bad_values_is_unusable(bad):
    h = Harness()
    h.feed(Connected())
    good = {
        "control_code": 0,
        "active": True,
        "phase": "idle",
        "grid_index": 1,
        "grid_direction": 1,
        "grid_size": 3,
        "target_hdg": 0.0,
        "interval_s": 1.0,
    }
    out = h.feed(RestoreState({**good, **bad}))
    assert [e.code for e in errors(out)] == ["scheduler.bad_retained_state"] and h.core.grid_index == 0


def test_restore_disabled_ignores_the_retained_state():
    h = Harness(restore_state=False)
    h.feed(Connected())
    assert (
        h.feed(
            RestoreState(
                {
                    "control_code": 0,
                    "active": True,
                    "phase": "idle",
                    "grid_index": 2,
                    "grid_direction": 1,
                    "grid_size": 3,
                    "interval_s": 1.0,
                }
            )
        )
        == []
    )
    h.fire()
    assert h.core.grid_index == 0


def test_a_later_retained_state_is_ignored():
    h = started()
    before = h.core.state()
    assert h.feed(RestoreState({**before, "grid_index": 2})) == []
    assert h.core.state() == before


def test_control_during_boot_is_answered_after_the_restore():
    h = Harness()
    h.feed(Connected())
    assert h.feed(ControlRequest("r1", {"interval_s": 9.0})) == []
    out = h.feed(
        RestoreState(
            {
                "control_code": 0,
                "active": True,
                "phase": "idle",
                "grid_index": 1,
                "grid_direction": 1,
                "grid_size": 3,
                "interval_s": 3.0,
            }
        )
    )
    assert kinds(out) == ["result:ok", "state:idle"]
    assert h.core.interval_s == 9.0 and h.core.grid_index == 1  # the request wins over the retained value


# ---- the cycle ------------------------------------------------------------------------------------
def test_full_cycle_move_settle_trigger_advance_interval():
    h = started()
    assert h.phase == "moving"
    out = h.feed(tel(0.01, 0.0), dt=0.5)  # still and within 0.05 deg
    assert kinds(out) == ["state:settling"]
    out = h.feed(tel(0.02, -0.01), dt=0.1)  # 100 ms < settle_ms
    assert kinds(out) == []
    out = h.feed(tel(0.02, -0.01), dt=0.06)  # 160 ms: settled
    assert kinds(out) == ["trigger", "state:idle"]  # no camera online: taken at once
    trig = pubs(out, TRIG)[0]
    assert trig == {
        "capture_id": "id2",
        "unix_ms": UNIX0 + 2660,
        "yaw_deg": 0.02,
        "pitch_deg": -0.01,
        "yaw_counts": 2,
        "pitch_counts": -1,
        "grid_index": 0,
    }
    st = pubs(out, STATE)[0]
    assert st["grid_index"] == 1 and st["captures_total"] == 1 and st["target"] is None
    assert st["last_capture"] == {"capture_id": "id2", "unix_ms": UNIX0 + 2660, "yaw_deg": 0.02, "pitch_deg": -0.01}
    assert h.core.next_deadline() == pytest.approx(h.t + 2.0)
    assert kinds(h.feed(tel(0.0), dt=1.0)) == []  # interval not elapsed: no move
    out = h.fire()
    assert moves(out)[0]["yaw_deg"] == 10.0


def test_ping_pong_order_through_the_grid_over_both_ends():
    h = started(grid={"yaw_deg": [0.0, 10.0, 20.0], "pitch_deg": [0.0, 5.0]}, settle_ms=0)  # 0,10,20 @0 then 20,10,0 @5
    visited = []
    for _ in range(12):
        target = h.core.target
        visited.append((target.yaw_deg, target.pitch_deg))
        h.feed(tel(target.yaw_deg, target.pitch_deg), dt=0.1)
        h.fire()
    assert visited == [
        (0, 0),
        (10, 0),
        (20, 0),
        (20, 5),
        (10, 5),
        (0, 5),
        (10, 5),
        (20, 5),
        (20, 0),
        (10, 0),
        (0, 0),
        (10, 0),
    ]


def test_a_passing_overshoot_never_counts_as_settled():
    h = started(settle_ms=150)
    # the axis swings through the target: in tolerance but not standstill
    for yaw in (-0.3, -0.02, 0.0, 0.03, 0.3, 0.4, 0.3, 0.02):
        assert kinds(h.feed(tel(yaw, 0.0, still=False), dt=0.05)) == []
    assert h.phase == "moving"
    # still within tolerance for 100 ms, then it moves again: the settle time starts over
    assert kinds(h.feed(tel(0.01), dt=0.05)) == ["state:settling"]
    assert kinds(h.feed(tel(0.01), dt=0.1)) == []
    assert kinds(h.feed(tel(0.01, still=False), dt=0.04)) == ["state:moving"]
    assert kinds(h.feed(tel(0.0), dt=0.05)) == ["state:settling"]
    assert kinds(h.feed(tel(0.0), dt=0.1)) == []
    assert kinds(h.feed(tel(0.0), dt=0.05)) == ["trigger", "state:idle"]


def test_still_but_outside_tolerance_or_one_axis_moving_is_not_settled():
    h = started(settle_ms=0)
    assert kinds(h.feed(tel(0.06, 0.0), dt=0.1)) == []  # yaw 0.06 > 0.05
    assert kinds(h.feed(tel(0.0, 0.051), dt=0.1)) == []  # pitch out
    assert kinds(h.feed(tel(0.0, 0.0, pitch_still=False), dt=0.1)) == []  # pitch still moving
    assert kinds(h.feed(tel(0.0, 0.0), dt=0.1)) == ["trigger", "state:idle"]


def test_yaw_is_compared_modulo_360():
    h = started(grid={"yaw_deg": [180.0], "pitch_deg": [0.0]}, settle_ms=0)
    out = h.feed(tel(-179.98, 0.0), dt=0.5)
    assert kinds(out) == ["trigger", "state:idle"]
    assert pubs(out, TRIG)[0]["yaw_deg"] == -179.98


def test_a_telemetry_gap_restarts_the_settle_time():
    h = started(settle_ms=150, telemetry_gap_s=1.0)
    h.feed(tel(0.0), dt=0.1)
    assert kinds(h.feed(tel(0.0), dt=2.0)) == []  # 2 s without telemetry: still-ness unproven
    assert kinds(h.feed(tel(0.0), dt=0.15)) == ["trigger", "state:idle"]


def test_yaw_only_telemetry_triggers_with_the_commanded_pitch():
    h = started(settle_ms=0)
    out = h.feed(tel(0.0, None), dt=0.1)
    trig = pubs(out, TRIG)[0]
    assert trig["pitch_deg"] == 0.0 and "pitch_counts" not in trig


def test_no_move_on_stale_telemetry_and_no_busy_timer_while_waiting():
    h = started(settle_ms=0, interval_s=2.0, telemetry_stale_s=3.0)
    h.feed(tel(0.0), dt=0.1)  # captured; next move due in 2 s
    h.t += 5.0  # telemetry stopped (link down)
    assert kinds(h.feed(TimerFired())) == []  # due, but no move that would be rejected and skip
    assert h.core.next_deadline() is None  # nothing to wake for until telemetry returns
    out = h.feed(tel(0.0), dt=1.0)
    assert moves(out)[0]["yaw_deg"] == 10.0


# ---- cameras ----------------------------------------------------------------------------------------
def test_capture_waits_for_a_frame_from_every_online_camera():
    h = started(settle_ms=0)
    h.feed(CameraStatus("cam0", True))
    h.feed(CameraStatus("cam1", True))
    h.feed(CameraStatus("cam2", False))
    out = h.feed(tel(0.0), dt=0.2)
    assert kinds(out) == ["trigger", "state:triggering"]
    cid = pubs(out, TRIG)[0]["capture_id"]
    assert kinds(h.feed(FrameArrived(cid, "cam0"), dt=0.1)) == []
    assert kinds(h.feed(FrameArrived("someone-else", "cam1"), dt=0.1)) == []  # correlated by capture id
    assert kinds(h.feed(FrameArrived(cid, "cam0"), dt=0.1)) == []  # a duplicate changes nothing
    out = h.feed(FrameArrived(cid, "cam1"), dt=0.1)
    assert kinds(out) == ["state:idle"]
    assert pubs(out, STATE)[0]["last_capture"]["capture_id"] == cid and h.core.grid_index == 1


def test_trigger_timeout_names_the_missing_cameras_and_advances():
    h = started(settle_ms=0, trigger_timeout_s=5.0)
    for label in ("cam0", "cam1", "cam3"):
        h.feed(CameraStatus(label, True))
    cid = pubs(h.feed(tel(0.0), dt=0.2), TRIG)[0]["capture_id"]
    h.feed(FrameArrived(cid, "cam1"), dt=1.0)
    assert h.core.next_deadline() == pytest.approx(h.t + 4.0)
    out = h.fire()
    assert kinds(out) == ["error:scheduler.trigger_timeout", "state:idle"]
    err = errors(out)[0]
    assert "cam0, cam3" in err.message and err.fields == {"capture_id": cid}
    assert h.core.grid_index == 1
    assert pubs(out, STATE)[0]["last_error"].startswith("scheduler.trigger_timeout")
    assert kinds(h.feed(FrameArrived(cid, "cam0"))) == []  # a late frame is ignored


def test_a_camera_going_offline_mid_capture_is_reported_and_not_waited_for():
    h = started(settle_ms=0)
    h.feed(CameraStatus("cam0", True))
    h.feed(CameraStatus("cam1", True))
    cid = pubs(h.feed(tel(0.0), dt=0.2), TRIG)[0]["capture_id"]
    h.feed(FrameArrived(cid, "cam0"))
    out = h.feed(CameraStatus("cam1", False))
    assert kinds(out) == ["error:scheduler.camera_lost", "state:idle"]
    assert h.core.cameras_online == {"cam0"}


# ---- timeouts and motor events ----------------------------------------------------------------------
def test_move_timeout_stops_skips_the_waypoint_and_waits_an_interval():
    h = started(move_timeout_s=15.0)
    first = h.core.target.command_id
    h.feed(tel(3.0, still=False), dt=14.0)
    assert h.core.next_deadline() == pytest.approx(h.t + 1.0)
    out = h.fire()
    assert kinds(out) == ["error:scheduler.move_timeout", "motor:stop", "state:idle"]
    assert first in errors(out)[0].message
    stop = pubs(out, MOTOR)[0]
    assert stop["action"] == "stop" and stop["command_id"] != first
    assert h.core.grid_index == 1
    out = h.fire()
    assert moves(out)[0]["yaw_deg"] == 10.0


def test_a_rejected_move_is_an_error_and_skips_the_waypoint():
    h = started()
    cmd = h.core.target.command_id
    assert kinds(h.feed(MotorEvent("accepted", cmd))) == []
    assert kinds(h.feed(MotorEvent("rejected", "old-command", "whatever"))) == []  # not the running move
    out = h.feed(MotorEvent("rejected", cmd, "yaw beyond soft limit"))
    assert kinds(out) == ["error:scheduler.move_rejected", "state:idle"]
    assert "yaw beyond soft limit" in errors(out)[0].message
    assert h.core.grid_index == 1


def test_motor_fault_blocks_moves_until_cleared_then_retries_the_same_waypoint():
    h = started()
    out = h.feed(tel(2.0, fault=True), dt=0.2)
    assert kinds(out) == ["error:scheduler.motor_fault", "state:fault"]
    assert h.core.next_deadline() is None
    assert kinds(h.feed(tel(2.0, fault=True), dt=0.2)) == []
    out = h.feed(tel(2.0), dt=0.2)
    assert kinds(out) == ["state:idle"]
    out = h.fire()
    assert moves(out)[0]["yaw_deg"] == 0.0 and h.core.grid_index == 0


def test_a_fault_seen_while_idle_enters_fault_before_moving():
    h = Harness()
    h.feed(Connected())
    h.fire()
    out = h.feed(tel(0.0, fault=True))
    assert kinds(out) == ["error:scheduler.motor_fault", "state:fault"]


# ---- operator overrides -----------------------------------------------------------------------------
def test_mode_switch_while_moving_retargets_at_once_with_pitch_held():
    h = started(grid={"yaw_deg": [0.0, 10.0], "pitch_deg": [15.0]})
    h.feed(tel(4.0, 7.0, still=False), dt=0.3)
    old = h.core.target.command_id
    out = h.feed(ControlRequest("req-1", {"control_code": 1, "target_hdg": 270.0, "correlation_id": "op-7"}))
    assert kinds(out) == ["result:ok", "motor:move", "state:moving"]
    move = moves(out)[0]
    assert move["yaw_deg"] == -90.0 and move["pitch_deg"] == 15.0 and move["command_id"] != old
    assert pubs(out, RESULT)[0] == {
        "correlation_id": "op-7",
        "request_id": "req-1",
        "accepted": True,
        "applied": {"control_code": 1, "target_hdg": 270.0},
    }
    assert kinds(h.feed(MotorEvent("rejected", old, "superseded"))) == []  # the replaced move's answer
    out = h.settle_at(-90.0, 15.0)
    trig = pubs(out, TRIG)[0]
    assert "grid_index" not in trig and h.core.grid_index == 0  # a heading capture does not advance the grid


def test_code_1_in_idle_moves_at_once_and_repeats_each_interval():
    h = started(settle_ms=0)
    h.feed(tel(0.0), dt=0.1)  # waypoint 0 captured, now idle for 2 s
    out = h.feed(ControlRequest("r", {"control_code": 1, "target_hdg": 90.0}), dt=0.5)
    assert kinds(out) == ["result:ok", "motor:move", "state:moving"]
    assert moves(out)[0]["yaw_deg"] == 90.0
    h.feed(tel(90.0), dt=0.5)
    assert h.phase == "idle"
    out = h.fire()
    assert moves(out)[0]["yaw_deg"] == 90.0  # same heading again after the interval


def test_heading_change_while_moving_retargets_and_code_0_returns_to_the_grid():
    h = started(control_code=1, target_hdg=10.0)
    assert h.core.target.yaw_deg == 10.0
    out = h.feed(ControlRequest("r", {"target_hdg": 20.0}), dt=0.1)
    assert moves(out)[0]["yaw_deg"] == 20.0
    out = h.feed(ControlRequest("r2", {"control_code": 0}), dt=0.1)
    assert moves(out)[0] == {"command_id": "id3", "action": "move", "yaw_deg": 0.0, "pitch_deg": 0.0}


def test_heading_nearest_the_current_yaw_is_chosen():
    h = started(control_code=1, target_hdg=180.0, yaw_limits_deg=(-180.0, 180.0))
    assert h.core.target.yaw_deg == 180.0  # current yaw 5: +180 is nearer than -180
    h2 = Harness(control_code=1, target_hdg=180.0)
    h2.boot(telemetry=tel(-170.0))
    assert h2.core.target.yaw_deg == -180.0


def test_mode_switch_while_triggering_moves_right_after_the_capture():
    h = started(settle_ms=0)
    h.feed(CameraStatus("cam0", True))
    cid = pubs(h.feed(tel(0.0), dt=0.1), TRIG)[0]["capture_id"]
    out = h.feed(ControlRequest("r", {"control_code": 1, "target_hdg": 45.0}))
    assert kinds(out) == ["result:ok", "state:triggering"]  # the exposure is not interrupted
    out = h.feed(FrameArrived(cid, "cam0"))
    assert kinds(out) == ["motor:move", "state:moving"]  # no interval wait
    assert moves(out)[0]["yaw_deg"] == 45.0 and h.core.grid_index == 1


def test_pause_while_moving_stops_and_resume_returns_to_the_same_waypoint():
    h = started()
    h.feed(tel(2.0, still=False), dt=0.2)
    out = h.feed(ControlRequest("p", {"active": False}))
    assert kinds(out) == ["result:ok", "motor:stop", "state:idle"]
    assert h.core.next_deadline() is None
    assert kinds(h.feed(tel(2.0), dt=30.0)) == []
    out = h.feed(ControlRequest("r", {"active": True}))
    assert kinds(out) == ["result:ok", "motor:move", "state:moving"]
    assert moves(out)[0]["yaw_deg"] == 0.0


def test_pause_while_idle_suppresses_the_next_move_and_resume_honours_the_interval():
    h = started(settle_ms=0)
    h.feed(tel(0.0), dt=0.1)
    assert kinds(h.feed(ControlRequest("p", {"active": False}), dt=0.5)) == ["result:ok", "state:idle"]
    assert h.core.next_deadline() is None
    out = h.feed(ControlRequest("r", {"active": True}), dt=0.5)  # 1 s since the capture: wait 1 s more
    assert kinds(out) == ["result:ok", "state:idle"]
    assert h.core.next_deadline() == pytest.approx(h.t + 1.0)
    assert moves(h.fire())[0]["yaw_deg"] == 10.0


def test_pause_while_triggering_lets_the_capture_finish_then_stays_put():
    h = started(settle_ms=0)
    h.feed(CameraStatus("cam0", True))
    cid = pubs(h.feed(tel(0.0), dt=0.1), TRIG)[0]["capture_id"]
    h.feed(ControlRequest("p", {"active": False}))
    assert kinds(h.feed(FrameArrived(cid, "cam0"))) == ["state:idle"]
    assert h.core.next_deadline() is None


def test_interval_change_reschedules_the_next_move():
    h = started(settle_ms=0)
    h.feed(tel(0.0), dt=0.1)
    end = h.t
    h.feed(ControlRequest("i", {"interval_s": 10.0}), dt=1.0)
    assert h.core.next_deadline() == pytest.approx(end + 10.0)
    out = h.feed(ControlRequest("i", {"interval_s": 0.5}), dt=0.0)  # already overdue: move now
    assert kinds(out) == ["result:ok", "motor:move", "state:moving"]


def test_an_unchanged_request_is_accepted_without_a_state_publish():
    h = started()
    assert kinds(h.feed(ControlRequest("x", {"active": True}))) == ["result:ok"]


def settling() -> Harness:
    h = started(settle_ms=500)
    assert kinds(h.feed(tel(0.0), dt=0.2)) == ["state:settling"]
    return h


def test_every_motion_exit_works_from_settling_too():
    h = settling()
    assert kinds(h.feed(ControlRequest("p", {"active": False}))) == ["result:ok", "motor:stop", "state:idle"]
    h = settling()
    assert kinds(h.feed(ControlRequest("c", {"control_code": 1, "target_hdg": 30.0}))) == [
        "result:ok",
        "motor:move",
        "state:moving",
    ]
    h = settling()
    assert kinds(h.feed(MotorEvent("rejected", h.core.target.command_id, "no"))) == [
        "error:scheduler.move_rejected",
        "state:idle",
    ]
    h = settling()
    assert kinds(h.feed(tel(0.0, fault=True), dt=0.1)) == ["error:scheduler.motor_fault", "state:fault"]
    h = settling()
    h.feed(tel(0.0, 0.0, pitch_still=False), dt=0.1)  # pitch wobbles: back to moving...
    h.feed(tel(0.0), dt=0.1)  # ...and settling again, until the move times out
    assert h.phase == "settling"
    assert kinds(h.fire()) == ["error:scheduler.move_timeout", "motor:stop", "state:idle"]


# ---- holds: a full spool, a motor link down ----------------------------------------------------------
def test_a_full_spool_holds_capture_with_a_clear_state_and_it_resumes_by_itself():
    h = started()
    h.feed(CameraStatus("cam0", True))
    cmd = h.core.target.command_id
    out = h.feed(CameraStatus("cam0", True, spool_full=True))
    assert kinds(out) == ["error:scheduler.held", "motor:stop", "state:held"]
    assert pubs(out, STATE)[0]["hold"] == ["cam0: spool full"] and h.core.target is None
    assert kinds(h.feed(MotorEvent("accepted", cmd))) == []
    assert kinds(h.feed(tel(0.0), dt=5.0)) == []  # telemetry keeps coming: still held, no move
    assert h.core.next_deadline() is None
    out = h.feed(CameraStatus("cam0", True, spool_full=False), dt=0.1)
    assert kinds(out) == ["motor:move", "state:moving"]
    assert moves(out)[0]["yaw_deg"] == 0.0 and h.core.grid_index == 0  # the same waypoint
    assert pubs(out, STATE)[-1]["hold"] is None


def test_a_hold_while_idle_and_two_reasons_need_both_cleared():
    h = started()
    capture_waypoint(h, 0.0)
    assert h.phase == "idle"
    out = h.feed(CameraStatus("cam1", True, spool_full=True))
    assert kinds(out) == ["error:scheduler.held", "state:held"]
    out = h.feed(MotorEvent("link_down", reason="port readable but returned no data"))
    assert kinds(out) == ["error:scheduler.held", "state:held"]
    assert pubs(out, STATE)[0]["hold"] == ["motor link down (port readable but returned no data)", "cam1: spool full"]
    out = h.feed(CameraStatus("cam1", True))
    assert h.phase == "held" and pubs(out, STATE)[0]["hold"] == ["motor link down (port readable but returned no data)"]
    h.feed(MotorEvent("link_up"), dt=1.0)
    assert h.phase == "idle"
    assert kinds(h.feed(tel(0.0), dt=0.1)) == []  # the interval since the last capture still counts
    out = h.fire()
    assert moves(out)[0]["yaw_deg"] == 10.0


def test_link_down_mid_settle_holds_on_the_waypoint_instead_of_skipping_it():
    h = started()
    h.feed(tel(0.0), dt=0.1)
    assert h.phase == "settling"
    cmd = h.core.target.command_id
    out = h.feed(MotorEvent("rejected", cmd, "link down", cause="link_down"))
    assert kinds(out) == ["error:scheduler.held", "motor:stop", "state:held"]
    assert h.core.grid_index == 0
    h.feed(MotorEvent("link_down", reason="pty closed"))
    out = h.feed(MotorEvent("link_up"), dt=4.0)
    assert kinds(out) == ["state:idle"]  # released, but the last telemetry is stale: wait for fresh
    out = h.feed(tel(3.0), dt=0.1)
    assert moves(out)[0]["yaw_deg"] == 0.0


def test_a_rejection_is_judged_by_its_cause_not_by_the_words_of_its_reason():
    h = started()
    h.feed(tel(0.0), dt=0.1)
    cmd = h.core.target.command_id
    out = h.feed(MotorEvent("rejected", cmd, "link down, says the firmware", cause="firmware"))
    assert kinds(out)[0] == "error:scheduler.move_rejected" and h.phase != "held"


# ---- the transition table -----------------------------------------------------------------------------
def test_an_edge_not_in_the_table_is_refused():
    with pytest.raises(IllegalTransition):
        next_phase(Phase.IDLE, Trigger.SETTLED)
    assert next_phase(Phase.SETTLING, Trigger.SETTLED) is Phase.TRIGGERING


def test_the_scenarios_above_walk_every_edge_of_the_transition_table(monkeypatch):
    seen: set[tuple[Phase, Trigger]] = set()

    def recording(phase, trigger):
        seen.add((phase, trigger))
        return next_phase(phase, trigger)

    monkeypatch.setattr(core_mod, "next_phase", recording)
    for name, fn in sorted(globals().items()):
        if name.startswith("test_") and callable(fn) and not inspect.signature(fn).parameters:
            fn()
    assert set(TRANSITIONS) - seen == set()
