"""Telling the supervisor the truth: sd_notify READY/WATCHDOG/STOPPING and a heartbeat file.

A service is alive while its broker connection is up and its main loop beats (the loop calls
`Pulse.beat()` on every pass). A timer thread checks that every INTERVAL_S; while it holds, it sends
`WATCHDOG=1` to `$NOTIFY_SOCKET` (systemd's watchdog) and touches `$FGC_HEARTBEAT_FILE` (a container
health check: `python -m fgc_common.health <file>`). `READY=1` goes out the first time it holds,
`STOPPING=1` when the service stops. A stuck loop or a lost bus therefore stops the beats, and the
supervisor, not the service, decides what to do.

The notify protocol is one datagram on an AF_UNIX socket (sd_notify(3)); a path starting with "@" is in
the abstract namespace. Without $NOTIFY_SOCKET (make run, tests) nothing is sent.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

log = logging.getLogger("fgc.common.liveness")

INTERVAL_S = 2.0  # how often the timer checks; WATCHDOG=1 goes out at least every 5 s (the contract)
FRESH_S = 10.0  # a loop that has not beaten for this long is not alive: no more watchdog pings
READY_POLL_S = 0.2  # how often the timer looks before the first READY=1
STALL_S = 60.0  # run_service treats a loop silent this long as a fatal error (exit 1, restart)


class Pulse:
    """The main loop's heartbeat, and the way a service reports a fatal error to run_service.

    beat() is a single store, cheap enough for every pass of a physics loop."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._clock = clock
        self._last: float | None = None
        self.failure: str | None = None
        self.failed = threading.Event()

    def beat(self) -> None:
        self._last = self._clock()

    def age(self) -> float | None:
        """Seconds since the last beat; None before the first one."""
        last = self._last
        return None if last is None else self._clock() - last

    def fresh(self, within_s: float = FRESH_S) -> bool:
        age = self.age()
        return age is not None and age <= within_s

    def fail(self, reason: str) -> None:
        """A fatal error: run_service stops the service and exits 1, so the supervisor restarts it."""
        if self.failure is None:
            self.failure = reason
        self.failed.set()


def notify(state: str, socket_path: str | None) -> bool:
    """Send one sd_notify datagram (e.g. "READY=1"); False when there is no socket or it failed."""
    if not socket_path:
        return False
    if socket_path[0] == "@":
        address = "\0" + socket_path[1:]  # abstract namespace
    elif socket_path[0] == "/":
        address = socket_path
    else:
        log.warning("NOTIFY_SOCKET=%r is neither a path nor an abstract name: not notifying", socket_path)
        return False
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.connect(address)
            sock.sendall(state.encode())
    except OSError as exc:
        log.warning("sd_notify %s to %s failed: %s", state.replace("\n", " "), socket_path, exc)
        return False
    return True


def touch(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a"):
        pass
    os.utime(path)


class Liveness:
    """The timer that turns "bus connected and loop fresh" into notify datagrams and file touches."""

    def __init__(
        self,
        pulse: Pulse | None,
        connected: Callable[[], bool],
        *,
        notify_socket: str | None = None,
        heartbeat_file: Path | None = None,
        interval_s: float = INTERVAL_S,
        fresh_s: float = FRESH_S,
    ):
        self.pulse = pulse
        self.connected = connected
        self.notify_socket = notify_socket
        self.heartbeat_file = heartbeat_file
        self.interval_s = interval_s
        self.fresh_s = fresh_s
        self.ready = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def from_env(cls, env: Mapping[str, str], pulse: Pulse | None, connected: Callable[[], bool]) -> Liveness:
        heartbeat = env.get("FGC_HEARTBEAT_FILE") or None
        return cls(
            pulse,
            connected,
            notify_socket=env.get("NOTIFY_SOCKET") or None,
            heartbeat_file=Path(heartbeat) if heartbeat else None,
        )

    def alive(self) -> bool:
        """Bus connected and loop fresh (a service without a loop of its own has no pulse)."""
        return self.connected() and (self.pulse is None or self.pulse.fresh(self.fresh_s))

    def check(self) -> bool:
        """One tick of the timer: beat outward if alive. Returns whether it was."""
        if not self.alive():
            return False
        if not self.ready:
            self.ready = True
            notify("READY=1", self.notify_socket)
            log.info("ready")
        notify("WATCHDOG=1", self.notify_socket)
        if self.heartbeat_file is not None:
            try:
                touch(self.heartbeat_file)
            except OSError as exc:
                log.warning("cannot touch heartbeat file %s: %s", self.heartbeat_file, exc)
        return True

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="liveness", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """STOPPING=1, and no more beats: the supervisor knows this stop is on purpose."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(self.interval_s + 1.0)
            self._thread = None
        notify("STOPPING=1", self.notify_socket)

    def _run(self) -> None:
        while True:
            try:
                self.check()
            except Exception:  # the timer must outlive any surprise; a missing beat is what it reports
                log.exception("liveness check failed")
            # look often until ready, so READY=1 follows the first connection closely
            if self._stop.wait(self.interval_s if self.ready else min(self.interval_s, READY_POLL_S)):
                return
