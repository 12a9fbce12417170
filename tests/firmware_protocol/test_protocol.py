"""The firmware line protocol: parsing and formatting both directions, framing with a line cap."""

from __future__ import annotations

import pytest

import firmware_protocol as p
from firmware_protocol import AxisState, Command, Flags, LineBuffer, Overlong, ProtocolError, Reply, Status


def test_status_with_both_axes():
    st = p.parse_line(b"ST Y:1,-1234,0 P:0,500,17\n")
    assert st == Status(p.AxisStatus(AxisState.MOVING, -1234, 0), p.AxisStatus(AxisState.IDLE, 500, 17))
    assert st.pitch.standstill and st.pitch.has(Flags.HOMED) and not st.pitch.fault


def test_status_pitch_absent():
    st = p.parse_line(b"ST Y:0,42,1")
    assert st.pitch is None and st.yaw.counts == 42 and st.yaw.standstill


def test_status_tolerates_crlf_and_extra_whitespace():
    assert p.parse_line(b"  ST  Y: 2 , -7 ,3\tP:3,+8,8 \r\n") == Status(
        p.AxisStatus(AxisState.HOMING, -7, 3), p.AxisStatus(AxisState.FAULT, 8, 8)
    )


def test_fault_from_state_or_flag():
    assert p.parse_line(b"ST Y:3,0,0").yaw.fault
    assert p.parse_line(b"ST Y:0,0,8").yaw.fault
    assert not p.parse_line(b"ST Y:0,0,7").yaw.fault


@pytest.mark.parametrize(
    "line",
    [
        b"ST Y:1,2",
        b"ST Y:9,0,0",
        b"ST Y:a,0,0",
        b"ST Y:0,0,-1",
        b"ST Y:0,0,65536",
        b"ST Y:0,99999999999,0",
        b"ST Y:0,3000000000,0",
        b"ST P:0,0,0",
        b"ST Y:0,0,0 P:0,0",
        b"ST Y:0,0,0 Q:0,0,0",
        b"ST Y:0,0,0 P:0,0,0 P:0,0,0",
        b"ST Y:0,0,0,",
        b"STY:0,0,0",
        b"st y:0,0,0",
        b"hello",
        b"\xff\xfeST Y:0,0,0",
        b"ST Y:0,\x000,0",
        b"OK",
        b"OK MOVE extra",
        b"ERR MOVE",
        b"ok MOVE",
        b"ST Y:0,1.5,0",
        b"ST Y:0,--1,0",
    ],
)
def test_garbage_is_a_protocol_error(line):
    with pytest.raises(ProtocolError):
        p.parse_line(line)


def test_blank_lines_are_not_errors():
    assert p.parse_line(b"") is None
    assert p.parse_line(b" \r\n") is None


def test_replies():
    assert p.parse_line(b"OK MOVE\r\n") == Reply("MOVE", True)
    assert p.parse_line(b"ERR MOVE yaw target 1 outside limits") == Reply("MOVE", False, "yaw target 1 outside limits")
    assert p.parse_line(b"ERR ? line too long") == Reply("?", False, "line too long")  # verb unknown


def test_status_round_trips_through_format():
    for st in (
        Status(p.AxisStatus(AxisState.MOVING, -(2**31), 0xFFFF), p.AxisStatus(AxisState.FAULT, 2**31 - 1, 8)),
        Status(p.AxisStatus(AxisState.IDLE, 0, 1)),
    ):
        assert p.parse_line(p.format_status(st)) == st
    assert p.format_status(Status(p.AxisStatus(AxisState.IDLE, -5, 17))) == b"ST Y:0,-5,17\n"


def test_reply_round_trip_and_sanitising():
    assert p.format_reply(Reply("STOP", True)) == b"OK STOP\n"
    line = p.format_reply(Reply("MOVE", False, "bad\nthing\x01"))
    assert line.count(b"\n") == 1 and p.parse_line(line) == Reply("MOVE", False, "bad thing\\x01")


def test_commands():
    assert p.format_command(Command("MOVE", -10, 20)) == b"MOVE -10,20\n"
    assert p.format_command(Command("STOP")) == b"STOP\n"
    assert p.parse_command(b"MOVE -10,20\r\n") == Command("MOVE", -10, 20)
    assert p.parse_command(b"  MOVE  5 , -6 ") == Command("MOVE", 5, -6)
    assert p.parse_command(b"HOME") == Command("HOME")
    assert p.parse_command(b"") is None
    with pytest.raises(ValueError):
        p.format_command(Command("MOVE", 2**31, 0))
    with pytest.raises(ValueError):
        p.format_command(Command("JUMP"))


@pytest.mark.parametrize(
    "line,verb",
    [
        (b"MOVE", "MOVE"),
        (b"MOVE 1", "MOVE"),
        (b"MOVE 1,2,3", "MOVE"),
        (b"MOVE x,2", "MOVE"),
        (b"MOVE 9999999999,0", "MOVE"),
        (b"STOP now", "STOP"),
        (b"jump", "JUMP"),
        (b"12", "?"),
        (b"\xff", None),
    ],
)
def test_bad_commands_name_their_verb(line, verb):
    with pytest.raises(ProtocolError) as exc:
        p.parse_command(line)
    assert exc.value.verb == verb


def test_line_buffer_joins_partial_lines():
    buf = LineBuffer()
    assert buf.feed(b"ST Y:0,") == []
    assert buf.pending == 7
    assert buf.feed(b"1,0\nST Y") == [b"ST Y:0,1,0"]
    assert buf.feed(b":0,2,0\r\n\n") == [b"ST Y:0,2,0\r", b""]
    assert buf.pending == 0


def test_line_buffer_caps_long_lines_and_recovers():
    buf = LineBuffer(16)
    out = buf.feed(b"x" * 10)
    out += buf.feed(b"y" * 10)  # now over the cap: reported once, the rest dropped
    out += buf.feed(b"z" * 10000)
    assert out == [Overlong(b"x" * 10 + b"y" * 6)]
    assert buf.pending == 0  # nothing of the long line is held
    assert buf.feed(b"zz\nOK STOP\n") == [b"OK STOP"]


def test_line_buffer_exact_cap_is_fine():
    buf = LineBuffer(8)
    assert buf.feed(b"12345678\n123456789\n") == [b"12345678", Overlong(b"12345678")]


def test_printable_escapes_and_truncates():
    assert p.printable(b"A\x00\xff") == "A\\x00\\xff"
    assert len(p.printable(b"\x01" * 1000)) == p.MAX_LINE_BYTES
