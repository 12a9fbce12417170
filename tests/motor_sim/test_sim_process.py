"""motor-sim as a real process: the protocol over its pty and its TCP port, the trace file, config errors."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import pytest

import firmware_protocol as protocol
from motor_gateway import link
from tests.harness.broker import REPO, free_port
from tests.harness.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

TRACE_FIELDS = {"unix_ms", "yaw_counts", "pitch_counts", "yaw_velocity", "pitch_velocity", "yaw_target", "pitch_target"}


class Conn:
    """Line-level access to the sim through the gateway's own link functions (pty) or a socket (TCP)."""

    def __init__(self, port=None, sock=None):
        self.port, self.sock = port, sock
        self.lines = protocol.LineBuffer()
        self.queue: list[bytes] = []

    def send(self, data: bytes) -> None:
        if self.sock is not None:
            self.sock.sendall(data)
        else:
            link.write_line(self.port, data)

    def _more(self) -> bytes:
        if self.sock is not None:
            data = self.sock.recv(4096)
            if not data:
                raise EOFError
            return data
        return link.read_some(self.port, 0.2)

    def next_line(self, pred=lambda parsed: True, timeout: float = 10.0):
        def take():
            while self.queue:
                parsed = protocol.parse_line(self.queue.pop(0))
                if parsed is not None and pred(parsed):
                    return parsed
            self.queue += [ln for ln in self.lines.feed(self._more()) if isinstance(ln, bytes)]
            return None

        return wait_until(take, timeout, "the expected line", interval=0)  # each try blocks in a read

    def reply(self, verb: str) -> protocol.Reply:
        return self.next_line(lambda p: isinstance(p, protocol.Reply) and p.verb == verb)

    def status(self, pred=lambda st: True) -> protocol.Status:
        return self.next_line(lambda p: isinstance(p, protocol.Status) and pred(p))


def exercise(conn: Conn) -> None:
    st = conn.status()
    assert st.yaw.standstill and st.pitch is not None
    conn.send(b"MOVE 1500,-700\n")
    assert conn.reply("MOVE") == protocol.Reply("MOVE", True)
    st = conn.status(lambda s: s.yaw.state == protocol.AxisState.MOVING)
    assert not st.yaw.standstill
    st = conn.status(lambda s: s.yaw.standstill and s.pitch.standstill)
    assert (st.yaw.counts, st.pitch.counts) == (1500, -700) and st.yaw.state == protocol.AxisState.IDLE
    conn.send(b"MOVE 0,9001\n")
    r = conn.reply("MOVE")
    assert not r.ok and "pitch" in r.reason
    conn.send(b"JUMP 1\n")
    assert conn.reply("JUMP").reason == "unknown command"
    conn.send(b"MOVE 1;2\r\n")
    assert not conn.reply("MOVE").ok
    conn.send(b"X" * 1000 + b"\n")
    assert conn.reply("?").reason == "line too long"
    conn.send(b"\n  \r\n")  # blank lines: no reply, no harm
    conn.send(b"STOP\n")
    assert conn.reply("STOP").ok
    st = conn.status()
    assert (st.yaw.counts, st.pitch.counts) == (1500, -700)  # none of the bad lines moved anything


def test_protocol_over_pty_and_tcp_with_trace(tmp_path, rig_config, stack):
    tcp = free_port()
    trace = tmp_path / "trace.jsonl"
    cfg = rig_config(motor_sim={"tcp_port": tcp, "trace_path": str(trace)})
    s = stack(cfg)
    s.start("motor_sim")
    pty_link = tmp_path / "run" / "motor-sim.pty"
    s.wait_file(pty_link)
    # the slave path is printed on stdout
    wait_until(lambda: os.path.realpath(pty_link) in s.log("motor_sim"), 5, "the pty path on stdout")

    port = link.open_port(str(pty_link), 115200)
    try:
        exercise(Conn(port=port))
    finally:
        port.close()

    sock = socket.create_connection(("127.0.0.1", tcp), timeout=5)
    conn = Conn(sock=sock)
    conn.send(b"MOVE 0,0\n")
    assert conn.reply("MOVE").ok
    conn.status(lambda st: st.yaw.standstill and st.yaw.counts == 0 and st.pitch.counts == 0)
    exercise(conn)
    # a second client takes over; the first is dropped
    sock2 = socket.create_connection(("127.0.0.1", tcp), timeout=5)
    Conn(sock=sock2).status()
    with pytest.raises((EOFError, ConnectionResetError)):
        while True:
            conn.next_line(timeout=5)
    sock.close()
    sock2.close()
    s.stop("motor_sim")

    records = [json.loads(line) for line in trace.read_text().splitlines()]
    assert len(records) > 100 and all(set(r) == TRACE_FIELDS for r in records)
    yaws = [r["yaw_counts"] for r in records]
    assert max(yaws) == pytest.approx(1540.0)  # passed 1500 by the overshoot, then settled back
    assert max(abs(r["yaw_velocity"]) for r in records) <= 6000.0 + 1e-6
    assert records[-1]["yaw_counts"] == 1500.0 and records[-1]["pitch_counts"] == -700.0
    assert all(b["unix_ms"] >= a["unix_ms"] for a, b in zip(records, records[1:]))


def test_yaw_only_firmware(tmp_path, rig_config, stack):
    s = stack(rig_config(motor_sim={"report_pitch": False}))
    s.start("motor_sim")
    pty_link = s.wait_file(tmp_path / "run" / "motor-sim.pty")
    port = link.open_port(str(pty_link), 115200)
    try:
        st = Conn(port=port).status()
        assert st.pitch is None
    finally:
        port.close()


@pytest.mark.parametrize(
    "table,override,needle",
    [
        ("motor_sim", {"yaw": {"accel_counts_s2": -1.0}}, "[motor_sim] yaw.accel_counts_s2"),
        ("motor_sim", {"telemetry_hz": "fast"}, "[motor_sim] telemetry_hz"),
        ("motor_sim", {"yaw": {"max_speed": 1.0}}, "yaw.max_speed"),
        ("motor_gateway", {"pitch": {"counts_per_degree": 0.0}}, "counts_per_degree must be finite and non-zero"),
        ("motor_gateway", {"prot": "x"}, "[motor_gateway] prot"),
    ],
)
def test_bad_config_fails_at_start_naming_the_key(table, override, needle, rig_config):
    cfg = rig_config(**{table: override})
    out = subprocess.run(
        [sys.executable, "-m", table, "--config", str(cfg)], cwd=REPO, capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 2
    assert needle in out.stderr
