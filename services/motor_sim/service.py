"""motor-sim's shell: one loop thread driving the physics, the pty/TCP ports, telemetry and the trace.

The fault switch is a signal: SIGUSR1 toggles a fault on yaw, SIGUSR2 on pitch (docs/firmware-protocol.md).
"""

from __future__ import annotations

import json
import logging
import selectors
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import firmware_protocol as protocol
from fgc_common.config import ServiceConfig
from fgc_common.liveness import Pulse

from .config import MotorSimSettings
from .physics import Firmware
from .transport import PtyPort, TcpPort

log = logging.getLogger("fgc.motor_sim.service")


class MotorSim:
    def __init__(
        self,
        cfg: MotorSimSettings,
        *,
        clock: Callable[[], float] = time.monotonic,
        wall_ms: Callable[[], int] = lambda: time.time_ns() // 1_000_000,
        install_signals: bool = True,
    ):
        self.cfg = cfg
        self.clock = clock
        self.wall_ms = wall_ms
        self.install_signals = install_signals
        self.firmware = Firmware(
            cfg.yaw.params(), cfg.pitch.params(), seed=cfg.seed, report_pitch=cfg.report_pitch, now=clock()
        )
        self.pty = PtyPort(cfg.pty_link) if cfg.pty_link else None
        self.tcp = TcpPort(cfg.tcp_host, cfg.tcp_port) if cfg.tcp_port else None
        self.tcp_address: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._fault_toggles: list[str] = []  # filled by the signal handler, applied by the loop
        self._trace: TextIO | None = None
        self.pulse = Pulse()  # beaten by the loop: what the supervisor's watchdog watches

    # ---- life -------------------------------------------------------------------------------
    def start(self) -> None:
        if self.pty is not None:
            path = self.pty.open()
            print(path, flush=True)  # the contract: the slave device path on stdout
            log.info("pty %s (link %s)", path, self.cfg.pty_link)
        if self.tcp is not None:
            self.tcp_address = self.tcp.open()
            log.info("listening on tcp %s:%s", *self.tcp_address)
        if self.cfg.trace_path:
            Path(self.cfg.trace_path).parent.mkdir(parents=True, exist_ok=True)
            self._trace = open(self.cfg.trace_path, "a", buffering=1, encoding="utf-8")
        if self.install_signals and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGUSR1, lambda *_: self._fault_toggles.append("yaw"))
            signal.signal(signal.SIGUSR2, lambda *_: self._fault_toggles.append("pitch"))
        self._thread = threading.Thread(target=self._run, name="motor-sim", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        for port in (self.pty, self.tcp):
            if port is not None:
                port.close()
        if self._trace is not None:
            self._trace.close()

    def toggle_fault(self, axis: str) -> None:
        self._fault_toggles.append(axis)

    # ---- the loop ---------------------------------------------------------------------------
    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        if self.pty is not None:
            sel.register(self.pty.fileno(), selectors.EVENT_READ, self.pty)
        if self.tcp is not None and self.tcp.server is not None:
            sel.register(self.tcp.server, selectors.EVENT_READ, "accept")
        step_s, tele_s = 1.0 / self.cfg.physics_hz, 1.0 / self.cfg.telemetry_hz
        next_step = next_tele = self.clock()
        client_registered = None
        while not self._stop.is_set():
            self.pulse.beat()
            if self.tcp is not None and self.tcp.client is not client_registered:
                if client_registered is not None:
                    sel.unregister(client_registered)
                client_registered = self.tcp.client
                if client_registered is not None:
                    sel.register(client_registered, selectors.EVENT_READ, self.tcp)
            timeout = max(0.0, min(next_step, next_tele) - self.clock())
            for key, _ in sel.select(timeout):
                try:
                    if key.data == "accept":
                        assert self.tcp is not None  # only its server socket is registered as "accept"
                        self.tcp.accept()
                    else:
                        self._serve(key.data)
                except Exception:  # one bad read must not stop the firmware
                    log.exception("port error")
            while self._fault_toggles:
                axis = self._fault_toggles.pop(0)
                ax = self.firmware.yaw if axis == "yaw" else self.firmware.pitch
                self.firmware.set_fault(axis, not ax.fault, self.clock())
                log.warning("fault on %s %s", axis, "set" if ax.fault else "cleared")
            now = self.clock()
            if now >= next_step:
                self.firmware.advance(now)
                self._write_trace()
                next_step = max(next_step + step_s, now - step_s)
            if now >= next_tele:
                line = protocol.format_status(self.firmware.status(now))
                self._broadcast(line)
                next_tele = max(next_tele + tele_s, now - tele_s)
        sel.close()

    def _serve(self, port: PtyPort | TcpPort) -> None:
        data = port.read()
        for line in port.lines.feed(data):
            port.write(self.respond(line))

    def respond(self, line: bytes | protocol.Overlong) -> bytes:
        """One host line -> the reply bytes (empty for a blank line)."""
        if isinstance(line, protocol.Overlong):
            return protocol.format_reply(protocol.Reply("?", False, "line too long"))
        try:
            cmd = protocol.parse_command(line)
        except protocol.ProtocolError as exc:
            log.info("bad command %s: %s", protocol.printable(line, 80), exc.reason)
            return protocol.format_reply(protocol.Reply(exc.verb or "?", False, exc.reason))
        if cmd is None:
            return b""
        reply = self.firmware.handle(cmd, self.clock())
        log.info("%s -> %s", protocol.printable(line, 80), "OK" if reply.ok else f"ERR {reply.reason}")
        return protocol.format_reply(reply)

    def _broadcast(self, line: bytes) -> None:
        for port in (self.pty, self.tcp):
            if port is not None:
                port.write(line)

    def _write_trace(self) -> None:
        if self._trace is None:
            return
        fw = self.firmware
        rec = {
            "unix_ms": self.wall_ms(),
            "yaw_counts": round(fw.yaw.pos, 3),
            "pitch_counts": round(fw.pitch.pos, 3),
            "yaw_velocity": round(fw.yaw.vel, 3),
            "pitch_velocity": round(fw.pitch.vel, 3),
            "yaw_target": round(fw.yaw.target, 3),
            "pitch_target": round(fw.pitch.target, 3),
        }
        self._trace.write(json.dumps(rec, separators=(",", ":")) + "\n")


def build(cfg: ServiceConfig[MotorSimSettings]) -> MotorSim:
    return MotorSim(cfg.service)
