"""The gateway against a fake firmware on a pty pair the test owns: garbage, partial and overlong lines,
replies it chooses, silence; plus how the port is opened (DTR/RTS never raised)."""

from __future__ import annotations

import os
import select
import time
import tty

import pytest
import serial

from motor_gateway import link
from tests.motor_gateway.helpers import assert_gateway_messages_valid, link_events, outcome, send_cmd

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


@pytest.fixture
def fake_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def read_line(fd: int, timeout: float = 5.0) -> bytes:
    buf = b""
    deadline = time.monotonic() + timeout
    while not buf.endswith(b"\n"):
        left = deadline - time.monotonic()
        assert left > 0, f"no line from the gateway (got {buf!r})"
        if select.select([fd], [], [], left)[0]:
            buf += os.read(fd, 1)
    return buf


def test_port_is_created_with_dtr_and_rts_low_before_open(fake_pty):
    _, path = fake_pty
    for url in (path, "socket://127.0.0.1:9"):
        port = link.make_port(url, 115200)
        assert not port.is_open
        assert port.dtr is False and port.rts is False
    port = link.open_port(path, 115200)
    try:
        assert port.is_open and port.dtr is False and port.rts is False
        with pytest.raises(serial.SerialException, match="exclusively lock"):
            link.open_port(path, 115200)  # a second gateway on the same device is refused
    finally:
        port.close()


def test_malformed_lines_are_counted_reported_and_the_gateway_keeps_working(fake_pty, rig_config, stack, probe):
    master, path = fake_pty
    cfg = rig_config(motor_gateway={"port": path, "silence_timeout_s": 0.0, "reply_timeout_s": 0.5})
    s = stack(cfg)
    s.start("motor_gateway")
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_up", timeout=15)

    os.write(master, b"ST Y:0,100,1 P:0,200,1\r\n")
    t = probe.wait_type("fgc.motor.telemetry.v1")[0].data
    assert t["yaw"]["degrees"] == 1.0 and t["pitch"]["degrees"] == 2.0 and t["malformed_lines"] == 0

    os.write(master, b"garbage\nST Y:zz\n\xff\xfe\x00\n")
    os.write(master, b"A" * 5000)  # no LF: must be capped, not buffered
    os.write(master, b"B" * 5000 + b"\n")
    os.write(master, b"ST Y:0,3")  # a partial line completed by the next write
    time.sleep(0.2)
    os.write(master, b"00,1\n")
    t = probe.wait_type("fgc.motor.telemetry.v1", where=lambda m: m.data["yaw"]["counts"] == 300)[0].data
    assert "pitch" not in t and t["malformed_lines"] == 4
    rep = probe.wait_type(
        "fgc.motor.event.v1",
        timeout=5,
        where=lambda m: m.data["kind"] == "malformed_lines" and m.data["malformed_lines"] == 4,
    )
    assert rep[0].data["last_malformed"] == "A" * 256

    # a burst of garbage is reported at most about once a second, never per line
    burst_at = time.monotonic()
    for i in range(200):
        os.write(master, b"noise %d\n" % i)
    probe.wait_type(
        "fgc.motor.event.v1",
        timeout=5,
        where=lambda m: m.data["kind"] == "malformed_lines" and m.data["malformed_lines"] == 204,
    )
    reports = [m for m in link_events(probe, "malformed_lines") if m.at >= burst_at]
    assert 1 <= len(reports) <= 3

    # commands still go out and replies still come back
    cid = send_cmd(probe, "stop")
    assert read_line(master) == b"STOP\n"
    os.write(master, b"OK STOP\n")
    assert outcome(probe, cid)["kind"] == "accepted"

    cid = send_cmd(probe, "move", yaw_deg=-1.5, pitch_deg=3.0)
    assert read_line(master) == b"MOVE -150,300\n"
    os.write(master, b"ERR MOVE busy right now\n")
    ev = outcome(probe, cid)
    assert ev["kind"] == "rejected" and ev["reason"] == "firmware: busy right now"

    cid = send_cmd(probe, "home")
    assert read_line(master) == b"HOME\n"  # the fake firmware never answers
    ev = outcome(probe, cid)
    assert ev["kind"] == "rejected" and "no reply" in ev["reason"]

    os.write(master, b"ST Y:3,0,8\n")
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "fault")
    assert s.alive("motor_gateway")
    assert not link_events(probe, "link_down")
    assert_gateway_messages_valid(probe)


def test_a_silent_firmware_is_a_lost_link_and_the_gateway_reopens(fake_pty, rig_config, stack, probe):
    master, path = fake_pty
    cfg = rig_config(motor_gateway={"port": path, "silence_timeout_s": 1.0, "reconnect_s": 0.3})
    s = stack(cfg)
    s.start("motor_gateway")
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_up", timeout=15)
    down = probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_down", timeout=10)
    assert "no data" in down[0].data["reason"]
    probe.wait_type("fgc.motor.event.v1", count=2, where=lambda m: m.data["kind"] == "link_up", timeout=10)
    os.write(master, b"ST Y:0,5,1\n")
    probe.wait_type("fgc.motor.telemetry.v1", where=lambda m: m.data["yaw"]["counts"] == 5)
    assert s.alive("motor_gateway")
    assert_gateway_messages_valid(probe)
