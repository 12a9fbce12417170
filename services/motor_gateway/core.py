"""motor-gateway's pure core: firmware lines in -> events out, bus commands in -> firmware bytes out.

No I/O and no clock of its own: every call is given `now` (monotonic seconds) and, where an event
carries wall time, `unix_ms`. The shell (service.py) serialises calls with one lock and publishes
what the calls return.

Command life: a valid command is written to the firmware and remembered; the firmware's OK makes it
`accepted`, its ERR (or no answer within reply_timeout_s, or the link dropping) makes it `rejected`
with the reason. Replies are matched in order per verb: the firmware answers commands in the order
it got them.
"""

from __future__ import annotations

import json
import logging
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import firmware_protocol as protocol
from fgc_common.registry import EventType
from fgc_common.registry import MotorRejectCause as Cause
from fgc_common.schemas import MAX_PAYLOAD_BYTES, too_deep
from firmware_protocol import AxisStatus, Command, Overlong, ProtocolError, Reply, Status

from .geometry import Axis, LimitError

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

log = logging.getLogger("fgc.motor_gateway.core")

TELEMETRY = EventType.MOTOR_TELEMETRY
EVENT = EventType.MOTOR_EVENT
MAX_PENDING = 32  # commands awaiting OK/ERR; beyond that the firmware is not keeping up
VERB = {"move": "MOVE", "stop": "STOP", "home": "HOME"}


@dataclass(frozen=True)
class Out:
    """One event for the shell to publish."""

    type: str
    data: dict[str, Any]


@dataclass
class Pending:
    command_id: str
    action: str
    deadline: float
    target_counts: dict[str, int] | None = None

    @property
    def verb(self) -> str:
        return VERB[self.action]


@dataclass
class GatewayCore:
    yaw: Axis
    pitch: Axis
    reply_timeout_s: float = 1.0
    malformed_report_s: float = 1.0
    port: str = ""
    link_up: bool = False
    malformed: int = 0
    last_status: Status | None = None
    pending: deque[Pending] = field(default_factory=deque)
    _faults: dict[str, bool] = field(default_factory=dict)
    _last_bad: str = ""
    _last_bad_reason: str = ""
    _reported_malformed: int = 0
    _last_report_at: float | None = None

    # ---- link ------------------------------------------------------------------------------
    def on_link_up(self, port: str, now: float) -> list[Out]:
        self.port, self.link_up = port, True
        self.last_status = None
        self._faults.clear()  # unknown until the first ST line; a fault still present is reported again
        return [Out(EVENT, {"kind": "link_up", "port": port[:512]})]

    def on_link_down(self, reason: str, now: float) -> list[Out]:
        if not self.link_up:
            return []
        self.link_up = False
        self.last_status = None
        out = [self._reject(p, "link down", Cause.LINK_DOWN) for p in self.pending]
        self.pending.clear()
        out.append(Out(EVENT, {"kind": "link_down", "port": self.port[:512], "reason": reason[:512]}))
        return out

    # ---- firmware -> bus ---------------------------------------------------------------------
    def on_line(self, line: bytes | Overlong, now: float, unix_ms: int) -> list[Out]:
        if isinstance(line, Overlong):
            return self._malformed(line.head, f"line longer than {protocol.MAX_LINE_BYTES} bytes", now)
        try:
            parsed = protocol.parse_line(line)
        except ProtocolError as exc:
            return self._malformed(line, exc.reason, now)
        if parsed is None:
            return []
        if isinstance(parsed, Reply):
            return self._on_reply(parsed, now)
        return self._on_status(parsed, unix_ms)

    def _on_status(self, st: Status, unix_ms: int) -> list[Out]:
        self.last_status = st
        data: dict[str, Any] = {
            "yaw": self._axis(self.yaw, st.yaw),
            "received_unix_ms": max(0, unix_ms),
            "malformed_lines": self.malformed,
        }
        if st.pitch is not None:
            data["pitch"] = self._axis(self.pitch, st.pitch)
        out = [Out(TELEMETRY, data)]
        for name, ax in (("yaw", st.yaw), ("pitch", st.pitch)):
            if ax is None:
                continue
            before = self._faults.get(name)
            self._faults[name] = ax.fault
            if ax.fault and not before:
                out.append(
                    Out(
                        EVENT,
                        {
                            "kind": "fault",
                            "axis": name,
                            "reason": f"{name} fault (state {ax.state.label}, flags {ax.flags})",
                        },
                    )
                )
            elif before and not ax.fault:
                out.append(Out(EVENT, {"kind": "fault_cleared", "axis": name, "reason": f"{name} fault cleared"}))
        return out

    @staticmethod
    def _axis(cal: Axis, a: AxisStatus) -> dict[str, Any]:
        return {
            "state": a.state.label,
            "counts": a.counts,
            "degrees": round(cal.degrees(a.counts), 6),
            "flags": a.flags,
            "standstill": a.standstill,
            "fault": a.fault,
            "limit_low": a.has(protocol.Flags.LIMIT_LOW),
            "limit_high": a.has(protocol.Flags.LIMIT_HIGH),
            "homed": a.has(protocol.Flags.HOMED),
        }

    def _on_reply(self, reply: Reply, now: float) -> list[Out]:
        match = next((i for i, p in enumerate(self.pending) if p.verb == reply.verb), None)
        if match is None:
            log.warning("unsolicited reply %s %s", "OK" if reply.ok else "ERR", reply.verb)
            return []
        out: list[Out] = []
        for _ in range(match):  # older commands the firmware skipped: it never answered them
            out.append(self._reject(self.pending.popleft(), "no reply from firmware", Cause.NO_REPLY))
        p = self.pending.popleft()
        if reply.ok:
            data: dict[str, Any] = {"kind": "accepted", "command_id": p.command_id, "action": p.action}
            if p.target_counts is not None:
                data["target_counts"] = p.target_counts
            out.append(Out(EVENT, data))
        else:
            out.append(self._reject(p, f"firmware: {reply.reason}", Cause.FIRMWARE))
        return out

    def _malformed(self, raw: bytes, reason: str, now: float) -> list[Out]:
        self.malformed += 1
        self._last_bad, self._last_bad_reason = protocol.printable(raw), reason
        log.debug("malformed line (%s): %s", reason, self._last_bad)
        return self._report_malformed(now)

    def _report_malformed(self, now: float) -> list[Out]:
        if self.malformed == self._reported_malformed:
            return []
        if self._last_report_at is not None and now - self._last_report_at < self.malformed_report_s:
            return []  # rate limit; tick() reports the rest when the period is over
        self._last_report_at, self._reported_malformed = now, self.malformed
        return [
            Out(
                EVENT,
                {
                    "kind": "malformed_lines",
                    "malformed_lines": self.malformed,
                    "last_malformed": self._last_bad[:256],
                    "reason": self._last_bad_reason[:512],
                    "port": self.port[:512],
                },
            )
        ]

    # ---- bus -> firmware ---------------------------------------------------------------------
    def on_command(self, data: dict[str, Any], now: float, retained: bool = False) -> tuple[list[Out], bytes | None]:
        """A schema-valid fgc.motor.cmd.v1 payload -> (events, bytes to write or None)."""
        cid, action = data["command_id"], data["action"]
        p = Pending(cid, action, now + self.reply_timeout_s)
        if retained:
            return [self._reject(p, "retained command ignored: commands are never retained", Cause.RETAINED)], None
        if not self.link_up:
            return [self._reject(p, "link down", Cause.LINK_DOWN)], None
        if len(self.pending) >= MAX_PENDING:
            return [self._reject(p, f"busy: {MAX_PENDING} commands await a firmware reply", Cause.BUSY)], None
        if action == "move":
            try:
                cur = self.last_status
                yaw = self.yaw.to_counts(data["yaw_deg"], cur.yaw.counts if cur else None)
                pitch = self.pitch.to_counts(data["pitch_deg"], cur.pitch.counts if cur and cur.pitch else None)
                line = protocol.format_command(Command("MOVE", yaw, pitch))
            except (LimitError, ValueError) as exc:
                return [self._reject(p, str(exc), Cause.INVALID)], None
            p.target_counts = {"yaw": yaw, "pitch": pitch}
        else:
            line = protocol.format_command(Command(VERB[action]))
        self.pending.append(p)
        return [], line

    def on_refused(self, command_id: str, action: str, reason: str) -> list[Out]:
        """A command the bus checks or the expiry refused: rejected at once, so the sender need not
        wait for a timeout (a move with an overflowing value, a stale one)."""
        return [self._reject(Pending(command_id, action, 0.0), reason, Cause.INVALID)]

    def on_write_failed(self, command_id: str, reason: str) -> list[Out]:
        """The shell could not write the command: reject it now (the link goes down separately)."""
        for p in list(self.pending):
            if p.command_id == command_id:
                self.pending.remove(p)
                return [self._reject(p, f"write failed: {reason}", Cause.WRITE_FAILED)]
        return []

    # ---- time ------------------------------------------------------------------------------
    def tick(self, now: float) -> list[Out]:
        out: list[Out] = []
        while self.pending and self.pending[0].deadline <= now:
            out.append(
                self._reject(
                    self.pending.popleft(), f"no reply from firmware within {self.reply_timeout_s:g} s", Cause.NO_REPLY
                )
            )
        out.extend(self._report_malformed(now))
        return out

    @staticmethod
    def _reject(p: Pending, reason: str, cause: Cause) -> Out:
        data = {"kind": "rejected", "command_id": p.command_id, "action": p.action, "reason": reason[:512]}
        return Out(EVENT, {**data, "cause": str(cause)})


def salvage_command(payload: bytes) -> tuple[str, str] | None:
    """(command_id, action) of a command that failed validation, when both can still be read.

    Lenient on purpose (NaN, huge integers and duplicate keys are read here): it only looks for the
    two strings the rejection must echo; nested, oversized and non-UTF-8 payloads are not read.
    """
    if len(payload) > MAX_PAYLOAD_BYTES or too_deep(payload):
        return None
    try:
        env = json.loads(payload.decode("utf-8"))
    except (ValueError, RecursionError):
        return None
    data = env.get("data") if isinstance(env, dict) else None
    if not isinstance(data, dict):
        return None
    cid, action = data.get("command_id"), data.get("action")
    if isinstance(cid, str) and 0 < len(cid) <= 64 and isinstance(action, str) and action in VERB:
        return cid, action
    return None
