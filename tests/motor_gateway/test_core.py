"""The gateway's pure core: lines in -> telemetry/events out, commands in -> firmware bytes out."""

from __future__ import annotations

import pytest

from fgc_common.schemas import store
from firmware_protocol import Overlong
from motor_gateway.core import GatewayCore, Out
from motor_gateway.geometry import Axis


def make_core(**kw) -> GatewayCore:
    core = GatewayCore(Axis("yaw", 100.0, 0, -180.0, 180.0, wrap=True), Axis("pitch", 100.0, 0, -45.0, 90.0), **kw)
    core.on_link_up("/dev/pts/9", 0.0)
    return core


def valid(outs: list[Out]) -> list[Out]:
    for o in outs:
        store().validate_data(o.type, o.data)
    return outs


def kinds(outs):
    return [o.data.get("kind", o.type) for o in outs]


def test_status_line_becomes_calibrated_telemetry():
    core = make_core()
    (tele,) = valid(core.on_line(b"ST Y:1,-1234,0 P:0,4500,17\r", 1.0, 1700000000000))
    assert tele.type == "fgc.motor.telemetry.v1"
    y, p = tele.data["yaw"], tele.data["pitch"]
    assert y == {
        "state": "moving",
        "counts": -1234,
        "degrees": -12.34,
        "flags": 0,
        "standstill": False,
        "fault": False,
        "limit_low": False,
        "limit_high": False,
        "homed": False,
    }
    assert p["degrees"] == 45.0 and p["standstill"] and p["homed"] and p["state"] == "idle"
    assert tele.data["received_unix_ms"] == 1700000000000


def test_yaw_only_telemetry_has_no_pitch():
    (tele,) = valid(make_core().on_line(b"ST Y:0,100,1", 1.0, 1))
    assert "pitch" not in tele.data and tele.data["yaw"]["degrees"] == 1.0


def test_move_is_converted_limited_and_acknowledged():
    core = make_core()
    outs, line = core.on_command({"command_id": "c1", "action": "move", "yaw_deg": 370.0, "pitch_deg": -10.5}, 1.0)
    assert outs == [] and line == b"MOVE 1000,-1050\n"
    (acc,) = valid(core.on_line(b"OK MOVE", 1.01, 0))
    assert acc.data == {
        "kind": "accepted",
        "command_id": "c1",
        "action": "move",
        "target_counts": {"yaw": 1000, "pitch": -1050},
    }
    assert not core.pending


def test_out_of_limit_move_is_rejected_without_writing():
    core = make_core()
    outs, line = core.on_command({"command_id": "c2", "action": "move", "yaw_deg": 0.0, "pitch_deg": 91.0}, 1.0)
    assert line is None
    (rej,) = valid(outs)
    assert rej.data["kind"] == "rejected" and rej.data["command_id"] == "c2"
    assert "pitch" in rej.data["reason"] and "outside limits" in rej.data["reason"]


def test_firmware_err_becomes_rejected_with_its_reason():
    core = make_core()
    core.on_command({"command_id": "h1", "action": "home"}, 1.0)
    (rej,) = valid(core.on_line(b"ERR HOME fault on yaw", 1.1, 0))
    assert rej.data == {
        "kind": "rejected",
        "command_id": "h1",
        "action": "home",
        "reason": "firmware: fault on yaw",
        "cause": "firmware",
    }


def test_replies_match_in_order_and_skipped_commands_are_rejected():
    core = make_core()
    assert core.on_command({"command_id": "a", "action": "stop"}, 1.0)[1] == b"STOP\n"
    core.on_command({"command_id": "b", "action": "home"}, 1.0)
    core.on_command({"command_id": "c", "action": "stop"}, 1.0)
    outs = valid(core.on_line(b"OK HOME", 1.1, 0))
    assert [(o.data["kind"], o.data["command_id"]) for o in outs] == [("rejected", "a"), ("accepted", "b")]
    assert valid(core.on_line(b"OK STOP", 1.1, 0))[0].data["command_id"] == "c"
    assert core.on_line(b"OK STOP", 1.2, 0) == []  # unsolicited: ignored, not fatal


def test_reply_timeout_rejects():
    core = make_core(reply_timeout_s=0.5)
    core.on_command({"command_id": "t", "action": "stop"}, 1.0)
    assert core.tick(1.4) == []
    (rej,) = valid(core.tick(1.5))
    assert rej.data["command_id"] == "t" and "no reply" in rej.data["reason"]


def test_commands_while_link_down_or_retained_are_rejected():
    core = make_core()
    core.on_command({"command_id": "p", "action": "stop"}, 1.0)
    outs = valid(core.on_link_down("peer closed", 2.0))
    assert kinds(outs) == ["rejected", "link_down"]
    assert outs[0].data["reason"] == "link down" and outs[1].data["reason"] == "peer closed"
    assert outs[0].data["cause"] == "link_down"
    assert core.on_link_down("again", 2.1) == []  # reported once
    outs, line = core.on_command({"command_id": "d", "action": "move", "yaw_deg": 1.0, "pitch_deg": 1.0}, 3.0)
    assert line is None and outs[0].data["reason"] == "link down"
    assert kinds(valid(core.on_link_up("/dev/pts/9", 4.0))) == ["link_up"]
    outs, line = core.on_command({"command_id": "r", "action": "stop"}, 5.0, retained=True)
    assert line is None and "retained" in outs[0].data["reason"] and outs[0].data["cause"] == "retained"


def test_malformed_lines_are_counted_and_reported_at_most_once_a_period():
    core = make_core(malformed_report_s=1.0)
    (first,) = valid(core.on_line(b"garbage", 10.0, 0))
    assert first.data["kind"] == "malformed_lines" and first.data["malformed_lines"] == 1
    assert first.data["last_malformed"] == "garbage" and first.data["reason"] == "unknown line"
    assert core.on_line(b"ST Y:zz", 10.1, 0) == []
    assert core.on_line(Overlong(b"x" * 256), 10.2, 0) == []
    (tele,) = core.on_line(b"ST Y:0,0,1", 10.3, 0)  # good lines keep flowing, carrying the count
    assert tele.data["malformed_lines"] == 3
    assert core.tick(10.9) == []
    (second,) = valid(core.tick(11.0))
    assert second.data["malformed_lines"] == 3 and "longer than" in second.data["reason"]
    assert core.tick(12.5) == []  # nothing new: no report


def test_non_printable_garbage_is_reported_safely():
    core = make_core()
    (rep,) = valid(core.on_line(b"\x00\xff" * 200, 1.0, 0))
    assert rep.data["last_malformed"].startswith("\\x00\\xff") and len(rep.data["last_malformed"]) <= 256


def test_fault_and_fault_cleared_on_flag_changes():
    core = make_core()
    assert kinds(core.on_line(b"ST Y:0,0,1 P:0,0,1", 1.0, 0)) == ["fgc.motor.telemetry.v1"]
    outs = valid(core.on_line(b"ST Y:3,0,9 P:0,0,1", 1.1, 0))
    assert kinds(outs) == ["fgc.motor.telemetry.v1", "fault"] and outs[1].data["axis"] == "yaw"
    assert kinds(core.on_line(b"ST Y:3,0,9 P:0,0,1", 1.2, 0)) == ["fgc.motor.telemetry.v1"]  # once per change
    outs = valid(core.on_line(b"ST Y:0,0,1 P:0,0,8", 1.3, 0))
    assert kinds(outs) == ["fgc.motor.telemetry.v1", "fault_cleared", "fault"]
    assert [o.data["axis"] for o in outs[1:]] == ["yaw", "pitch"]


def test_fault_present_at_link_up_is_reported():
    core = make_core()
    assert kinds(core.on_line(b"ST Y:3,0,8", 1.0, 0)) == ["fgc.motor.telemetry.v1", "fault"]


@pytest.mark.parametrize("yaw,pitch", [(0.0, 1e300), (1e300, 0.0)])
def test_absurd_targets_are_rejected(yaw, pitch):
    outs, line = make_core().on_command({"command_id": "x", "action": "move", "yaw_deg": yaw, "pitch_deg": pitch}, 1.0)
    assert line is None and valid(outs)[0].data["kind"] == "rejected"


def test_wrap_uses_the_current_position():
    core = GatewayCore(Axis("yaw", 100.0, 0, -270.0, 270.0, wrap=True), Axis("pitch", 100.0, 0, -45.0, 90.0))
    core.on_link_up("p", 0.0)
    core.on_line(b"ST Y:0,25000,1 P:0,0,1", 1.0, 0)
    _, line = core.on_command({"command_id": "w", "action": "move", "yaw_deg": -90.0, "pitch_deg": 0.0}, 1.0)
    assert line == b"MOVE 27000,0\n"
