"""The motor firmware's line protocol, implemented once: parse and format both directions (pure, no I/O).

The gateway parses status lines and replies with it; the simulator parses commands and formats its
status lines and replies with it; the tests use it for both. The contract is docs/firmware-protocol.md.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import IntEnum, IntFlag

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

MAX_LINE_BYTES = 256  # a longer line is malformed; the reader never buffers more than this
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
FLAGS_MAX = 0xFFFF


class AxisState(IntEnum):
    IDLE = 0
    MOVING = 1
    HOMING = 2
    FAULT = 3

    @property
    def label(self) -> str:
        return self.name.lower()


class Flags(IntFlag):
    STANDSTILL = 1 << 0
    LIMIT_LOW = 1 << 1
    LIMIT_HIGH = 1 << 2
    FAULT = 1 << 3
    HOMED = 1 << 4


VERBS = ("MOVE", "STOP", "HOME")


class ProtocolError(ValueError):
    """A line that does not follow the protocol; `verb` is set when the line named a command."""

    def __init__(self, reason: str, verb: str | None = None):
        super().__init__(reason)
        self.reason = reason
        self.verb = verb


# ---- values ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AxisStatus:
    state: AxisState
    counts: int
    flags: int

    def has(self, flag: Flags) -> bool:
        return bool(self.flags & flag)

    @property
    def standstill(self) -> bool:
        return self.has(Flags.STANDSTILL)

    @property
    def fault(self) -> bool:
        # either signal means fault: a firmware may set only one of them
        return self.state == AxisState.FAULT or self.has(Flags.FAULT)


@dataclass(frozen=True)
class Status:
    yaw: AxisStatus
    pitch: AxisStatus | None = None


@dataclass(frozen=True)
class Reply:
    verb: str
    ok: bool
    reason: str = ""


@dataclass(frozen=True)
class Command:
    verb: str  # MOVE, STOP or HOME
    yaw: int | None = None  # MOVE targets in counts
    pitch: int | None = None


# ---- framing -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Overlong:
    """Marker for a line that exceeded the cap; `head` is its first bytes, for the report."""

    head: bytes


class LineBuffer:
    """Splits a byte stream into lines at LF, holding at most max_bytes of an unfinished line.

    A line longer than the cap is emitted once as Overlong and the rest of it (up to the next LF) is
    dropped, so a firmware that never sends LF cannot make the reader buffer without bound.
    """

    def __init__(self, max_bytes: int = MAX_LINE_BYTES):
        self.max_bytes = max_bytes
        self._buf = bytearray()
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes | Overlong]:
        out: list[bytes | Overlong] = []
        start = 0
        while start < len(data):
            nl = data.find(b"\n", start)
            chunk = data[start:] if nl < 0 else data[start:nl]
            if self._discarding:
                pass
            elif len(self._buf) + len(chunk) > self.max_bytes:
                out.append(Overlong(bytes(self._buf + chunk[: self.max_bytes])[: self.max_bytes]))
                self._buf.clear()
                self._discarding = True
            else:
                self._buf += chunk
            if nl < 0:
                break
            if not self._discarding:
                out.append(bytes(self._buf))
            self._buf.clear()
            self._discarding = False
            start = nl + 1
        return out

    def reset(self) -> None:
        """Forget a partial line (after the link dropped)."""
        self._buf.clear()
        self._discarding = False

    @property
    def pending(self) -> int:
        return len(self._buf)


def decode(line: bytes) -> str:
    """Bytes of one line -> text without CR/LF and surrounding blanks; non-ASCII is a ProtocolError."""
    try:
        text = line.decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError("non-ASCII bytes") from None
    text = text.strip(" \t\r\n")
    if any((ord(c) < 0x20 and c != "\t") or ord(c) == 0x7F for c in text):
        raise ProtocolError("control characters")
    return text


def printable(line: bytes | str, limit: int = MAX_LINE_BYTES) -> str:
    """A line made safe for a report: non-printable bytes escaped, at most `limit` characters."""
    raw = line.encode("latin-1", "replace") if isinstance(line, str) else line
    text = "".join(chr(b) if 0x20 <= b < 0x7F else f"\\x{b:02x}" for b in raw)
    return text[:limit]


# ---- firmware -> host --------------------------------------------------------------------------

_INT = r"[+-]?\d{1,10}"
_AXIS = rf"(\d)\s*,\s*({_INT})\s*,\s*(\d{{1,5}})"
_ST = re.compile(rf"ST[ \t]+Y:\s*{_AXIS}(?:[ \t]+P:\s*{_AXIS})?")
_REPLY = re.compile(r"(OK|ERR)[ \t]+([A-Z]{1,16}|\?)(?:[ \t]+(.*))?")


def _axis(state: str, counts: str, flags: str) -> AxisStatus:
    s, c, f = int(state), int(counts), int(flags)
    if s not in AxisState._value2member_map_:
        raise ProtocolError(f"unknown axis state {s}")
    if not INT32_MIN <= c <= INT32_MAX:
        raise ProtocolError(f"counts {c} out of int32 range")
    if f > FLAGS_MAX:
        raise ProtocolError(f"flags {f} exceed 16 bits")
    return AxisStatus(AxisState(s), c, f)


def parse_line(line: bytes | str) -> Status | Reply | None:
    """One firmware line -> Status or Reply; None for a blank line; ProtocolError for anything else."""
    text = decode(line) if isinstance(line, bytes) else line.strip(" \t\r\n")
    if not text:
        return None
    if len(text) > MAX_LINE_BYTES:
        raise ProtocolError("line too long")
    m = _ST.fullmatch(text)
    if m:
        yaw = _axis(*m.group(1, 2, 3))
        pitch = _axis(*m.group(4, 5, 6)) if m.group(4) is not None else None
        return Status(yaw, pitch)
    m = _REPLY.fullmatch(text)
    if m:
        kind, verb, reason = m.group(1), m.group(2), (m.group(3) or "").strip()
        if kind == "OK" and reason:
            raise ProtocolError("OK reply with trailing text")
        if kind == "ERR" and not reason:
            raise ProtocolError("ERR reply without a reason")
        return Reply(verb, kind == "OK", reason)
    if text.startswith("ST"):
        raise ProtocolError("malformed ST line")
    raise ProtocolError("unknown line")


def _axis_text(a: AxisStatus) -> str:
    return f"{int(a.state)},{a.counts},{a.flags}"


def format_status(status: Status) -> bytes:
    line = f"ST Y:{_axis_text(status.yaw)}"
    if status.pitch is not None:
        line += f" P:{_axis_text(status.pitch)}"
    return (line + "\n").encode("ascii")


def format_reply(reply: Reply) -> bytes:
    if reply.ok:
        return f"OK {reply.verb}\n".encode("ascii")
    reason = printable(reply.reason.replace("\n", " "), 200) or "error"
    return f"ERR {reply.verb} {reason}\n".encode("ascii")


# ---- host -> firmware --------------------------------------------------------------------------

_MOVE_ARGS = re.compile(rf"({_INT})\s*,\s*({_INT})")


def parse_command(line: bytes | str) -> Command | None:
    """One host line -> Command; None for a blank line; ProtocolError (with .verb when known) otherwise."""
    text = decode(line) if isinstance(line, bytes) else line.strip(" \t\r\n")
    if not text:
        return None
    verb, _, args = text.partition(" ")
    args = args.strip()
    if verb not in VERBS:
        raise ProtocolError("unknown command", verb=_verb_token(verb))
    if verb == "MOVE":
        m = _MOVE_ARGS.fullmatch(args)
        if not m:
            raise ProtocolError("expected MOVE <yaw_counts>,<pitch_counts>", verb)
        yaw, pitch = int(m.group(1)), int(m.group(2))
        if not (INT32_MIN <= yaw <= INT32_MAX and INT32_MIN <= pitch <= INT32_MAX):
            raise ProtocolError("counts out of int32 range", verb)
        return Command(verb, yaw, pitch)
    if args:
        raise ProtocolError(f"{verb} takes no arguments", verb)
    return Command(verb)


def _verb_token(word: str) -> str:
    """The verb echoed in an ERR reply to an unknown command: letters only, or '?'."""
    cleaned = "".join(c for c in word.upper() if "A" <= c <= "Z")[:16]
    return cleaned or "?"


def format_command(command: Command) -> bytes:
    if command.verb == "MOVE":
        if command.yaw is None or command.pitch is None:
            raise ValueError("MOVE needs yaw and pitch counts")
        for v in (command.yaw, command.pitch):
            if not INT32_MIN <= v <= INT32_MAX:
                raise ValueError(f"counts {v} out of int32 range")
        return f"MOVE {command.yaw},{command.pitch}\n".encode("ascii")
    if command.verb not in VERBS:
        raise ValueError(f"unknown verb {command.verb!r}")
    return f"{command.verb}\n".encode("ascii")
