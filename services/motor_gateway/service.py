"""motor-gateway's shell: a link thread owning the serial port, bus handlers feeding commands in.

One lock serialises every call into the pure core (link thread and paho's network thread both call
it); writes to the port happen outside that lock so a stuck port never blocks telemetry handling.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import serial

from fgc_common.bus import Bus, Event
from fgc_common.bus_base import BusBase, RawMessage, Rejection
from fgc_common.config import ServiceConfig
from fgc_common.envelope import expired_reason
from fgc_common.liveness import Pulse
from fgc_common.registry import ErrorCode, EventType, kind
from firmware_protocol import LineBuffer

from . import link
from .config import MotorGatewaySettings
from .core import GatewayCore, Out, salvage_command

log = logging.getLogger("fgc.motor_gateway.service")

SERVICE = "motor_gateway"
MAX_AGE_MS = (kind(EventType.MOTOR_CMD).expiry_s or 0) * 1000  # 0: never (a kind without expiry)


class MotorGateway:
    def __init__(
        self,
        cfg: ServiceConfig[MotorGatewaySettings],
        *,
        bus: BusBase | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_ms: Callable[[], int] = lambda: time.time_ns() // 1_000_000,
    ):
        s = cfg.service
        self.settings = s
        self.bus = bus or Bus(cfg.broker, cfg.rig.name, SERVICE, config_digest=cfg.digest)
        self.core = GatewayCore(
            s.yaw.axis("yaw"),
            s.pitch.axis("pitch"),
            reply_timeout_s=s.reply_timeout_s,
            malformed_report_s=s.malformed_report_s,
        )
        self.clock, self.wall_ms = clock, wall_ms
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._port: serial.Serial | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.pulse = Pulse()  # beaten by the link thread, whether the link is up or not

    # ---- life -------------------------------------------------------------------------------
    def start(self) -> None:
        self.subscribe()
        self.bus.start(wait_s=5)
        self._thread = threading.Thread(target=self._run, name="motor-link", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        # say so while the bus is still up: commands awaiting a reply are rejected, the link is down
        self._publish(self._call(self.core.on_link_down, "gateway stopping", self.clock()))
        self.bus.stop()

    # ---- publishing -------------------------------------------------------------------------
    def _publish(self, outs: list[Out]) -> None:
        for o in outs:
            try:
                self.bus.publish(o.type, o.data)
            except Exception:  # an invalid outgoing event is a bug; log it, keep the link alive
                log.exception("could not publish %s %s", o.type, o.data)

    def _call(self, fn, *args, **kwargs):
        with self._lock:
            result = fn(*args, **kwargs)
        return result

    # ---- bus -> firmware --------------------------------------------------------------------
    def subscribe(self) -> None:
        """Wire the bus handler (start() calls it; the fuzz tests drive it without a broker)."""
        # a command the bus refuses (invalid, overflowing, retained) is still answered with `rejected`
        self.bus.subscribe_event(EventType.MOTOR_CMD, self._on_command, on_invalid=self._on_invalid)

    def _on_invalid(self, rejection: Rejection, msg: RawMessage) -> None:
        """The bus refused a command (and published the fgc.error): answer it with `rejected` at once
        when its command_id and action can still be read, so the sender need not wait for a timeout."""
        ids = salvage_command(bytes(msg.payload))
        if ids is not None:
            self._publish(self._call(self.core.on_refused, ids[0], ids[1], f"{rejection.code}: {rejection.reason}"))

    def _on_command(self, ev: Event) -> None:
        # commands expire (docs/events.md): one whose envelope time is too far from now is not run
        reason = expired_reason(ev.envelope, MAX_AGE_MS, self.wall_ms())
        if reason is not None:
            message = f"command {ev.data['command_id']!r} {reason}"
            log.warning("refused command on %s: %s", ev.topic, message)
            self.bus.error(ErrorCode.INPUT_EXPIRED, message, topic=ev.topic, input=ev.payload)
            answer = f"{ErrorCode.INPUT_EXPIRED}: {message}"
            self._publish(self._call(self.core.on_refused, ev.data["command_id"], ev.data["action"], answer))
            return
        outs, line = self._call(self.core.on_command, ev.data, self.clock(), retained=ev.retained)
        self._publish(outs)
        if line is None:
            return
        log.info("command %s %s -> %r", ev.data["command_id"], ev.data["action"], line)
        port = self._port
        try:
            if port is None:
                raise link.LinkLost("port closed")
            with self._write_lock:
                link.write_line(port, line)
        except link.LinkLost as exc:
            # the link thread notices the dead port on its next read and reports link_down
            self._publish(self._call(self.core.on_write_failed, ev.data["command_id"], str(exc)))

    # ---- firmware -> bus --------------------------------------------------------------------
    def _run(self) -> None:
        s = self.settings
        last_error = ""
        while not self._stop.is_set():
            try:
                port = link.open_port(s.port, s.baudrate)
            except (serial.SerialException, OSError, ValueError) as exc:
                if str(exc) != last_error:  # log each new reason once, not every retry
                    log.warning("cannot open %s: %s; retrying every %g s", s.port, exc, s.reconnect_s)
                    last_error = str(exc)
                self._idle(s.reconnect_s)
                continue
            last_error = ""
            log.info("link up on %s", s.port)
            self._port = port
            self._publish(self._call(self.core.on_link_up, s.port, self.clock()))
            reason = self._pump(port)
            self._port = None
            with self._write_lock:
                try:
                    port.close()
                except Exception:
                    pass
            if reason is None:
                return  # stopping
            log.warning("link down on %s: %s", s.port, reason)
            self._publish(self._call(self.core.on_link_down, reason, self.clock()))
            self._idle(s.reconnect_s)

    def _pump(self, port: serial.Serial) -> str | None:
        """Read lines until the link is lost (returns the reason) or the service stops (None)."""
        lines = LineBuffer()
        last_rx = self.clock()
        silence = self.settings.silence_timeout_s
        while not self._stop.is_set():
            self.pulse.beat()
            try:
                data = link.read_some(port)
            except link.LinkLost as exc:
                return str(exc)
            now = self.clock()
            if data:
                last_rx = now
                wall = self.wall_ms()
                for line in lines.feed(data):
                    self._publish(self._call(self.core.on_line, line, now, wall))
            elif silence and now - last_rx > silence:
                return f"no data for {silence:g} s"
            self._publish(self._call(self.core.tick, now))
        return None

    def _idle(self, seconds: float) -> None:
        """Wait while the link is down, still expiring timeouts and flushing reports."""
        deadline = self.clock() + seconds
        while not self._stop.is_set() and self.clock() < deadline:
            self.pulse.beat()
            self._stop.wait(min(0.1, max(0.0, deadline - self.clock())))
            self._publish(self._call(self.core.tick, self.clock()))


def build(cfg: ServiceConfig[MotorGatewaySettings], bus: BusBase | None = None) -> MotorGateway:
    return MotorGateway(cfg, bus=bus)
