"""fgc_common.liveness and .health: sd_notify datagrams on a real AF_UNIX socket, the heartbeat file,
and the rule that both beat only while the bus is connected and the main loop is fresh."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest

from fgc_common import health
from fgc_common.liveness import Liveness, Pulse, notify
from tests.harness.wait import wait_until


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(params=["path", "abstract"])
def notify_socket(request, tmp_path: Path):
    """(NOTIFY_SOCKET value, receiving socket), as systemd sets it: a file path or an @abstract name."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    if request.param == "path":
        name = str(tmp_path / "notify.sock")
        sock.bind(name)
    else:
        name = f"@fgc-test-notify-{os.getpid()}-{time.monotonic_ns()}"
        sock.bind("\0" + name[1:])
    sock.settimeout(0.0)
    yield name, sock
    sock.close()


def received(sock: socket.socket) -> list[str]:
    out = []
    while True:
        try:
            out.append(sock.recv(4096).decode())
        except BlockingIOError:
            return out


def test_notify_sends_one_datagram_to_a_path_or_an_abstract_socket(notify_socket):
    name, sock = notify_socket
    assert notify("READY=1", name)
    assert received(sock) == ["READY=1"]


def test_notify_without_a_socket_or_to_a_dead_one_is_false_and_harmless(tmp_path: Path):
    assert notify("READY=1", None) is False
    assert notify("READY=1", "") is False
    assert notify("READY=1", str(tmp_path / "nobody-listens.sock")) is False
    assert notify("READY=1", "vsock:2:1234") is False  # not supported: said so in the log, not raised


def test_pulse_age_freshness_and_failure():
    clock = FakeClock()
    pulse = Pulse(clock)
    assert pulse.age() is None and not pulse.fresh(10)
    pulse.beat()
    clock.t += 4
    assert pulse.age() == 4 and pulse.fresh(10)
    clock.t += 7
    assert not pulse.fresh(10)
    pulse.fail("first")
    pulse.fail("second")
    assert pulse.failed.is_set() and pulse.failure == "first"


def test_ready_once_then_watchdog_and_heartbeat_only_while_connected_and_fresh(notify_socket, tmp_path: Path):
    name, sock = notify_socket
    clock = FakeClock()
    pulse = Pulse(clock)
    connected = {"up": False}
    beat_file = tmp_path / "hb" / "scheduler"
    live = Liveness(
        pulse, lambda: connected["up"], notify_socket=name, heartbeat_file=beat_file, interval_s=2.0, fresh_s=10.0
    )
    pulse.beat()
    assert not live.check()  # loop fresh, bus down
    assert received(sock) == [] and not beat_file.exists()

    connected["up"] = True
    assert live.check()
    assert received(sock) == ["READY=1", "WATCHDOG=1"]
    assert beat_file.exists()
    assert live.check()
    assert received(sock) == ["WATCHDOG=1"]  # READY=1 only once

    clock.t += 11  # the loop stopped beating
    os.utime(beat_file, (0, 0))
    assert not live.check()
    assert received(sock) == [] and beat_file.stat().st_mtime == 0

    pulse.beat()
    connected["up"] = False  # the broker went away
    assert not live.check() and received(sock) == []


def test_timer_thread_beats_and_stop_says_stopping(notify_socket):
    name, sock = notify_socket
    pulse = Pulse()
    live = Liveness(pulse, lambda: True, notify_socket=name, interval_s=0.05)
    pulse.beat()
    live.start()
    sock.settimeout(5.0)
    first = sock.recv(4096).decode()
    sock.settimeout(0.0)
    pulse.beat()
    got: list[str] = [first]

    def two_watchdogs() -> bool:  # the loop keeps beating while we read what arrived
        pulse.beat()
        got.extend(received(sock))
        return got.count("WATCHDOG=1") >= 2

    wait_until(two_watchdogs, 5, "two WATCHDOG=1 datagrams", interval=0.02)
    live.stop()
    got += received(sock)
    assert got[0] == "READY=1" and got.count("READY=1") == 1
    assert got.count("WATCHDOG=1") >= 2
    assert got[-1] == "STOPPING=1"


def test_a_service_without_a_pulse_is_alive_while_its_bus_is():
    up = {"v": True}
    live = Liveness(None, lambda: up["v"])
    assert live.alive()
    up["v"] = False
    assert not live.alive()


def test_from_env_reads_the_socket_and_the_heartbeat_file():
    live = Liveness.from_env({"NOTIFY_SOCKET": "@x", "FGC_HEARTBEAT_FILE": "/tmp/hb"}, Pulse(), lambda: True)
    assert live.notify_socket == "@x" and live.heartbeat_file == Path("/tmp/hb")
    live = Liveness.from_env({}, Pulse(), lambda: True)
    assert live.notify_socket is None and live.heartbeat_file is None


def test_health_exit_codes(tmp_path: Path, capsys):
    beat = tmp_path / "hb"
    assert health.main([str(beat)]) == 1
    assert "unhealthy" in capsys.readouterr().err
    beat.touch()
    assert health.main([str(beat), "--max-age", "15"]) == 0
    old = time.time() - 20
    os.utime(beat, (old, old))
    assert health.main([str(beat)]) == 1
    assert "last touched 20." in capsys.readouterr().err
    assert health.main([str(beat), "--max-age", "30"]) == 0
