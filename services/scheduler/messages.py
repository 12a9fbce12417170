"""What goes into the scheduler core (inputs) and what comes out (publishes and errors). Pure data.

The shell turns each validated bus event into one of these inputs and publishes the outputs; the core
never sees MQTT. Time is not part of an input: it is passed alongside (see SchedulerCore.handle).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)


# ---- inputs ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Connected:
    """The bus (re)connected; the first one starts the wait for our retained state."""


@dataclass(frozen=True)
class RestoreState:
    """Our own retained fgc.scheduler.state.v1 data, as found on the broker at start."""

    data: Mapping[str, Any]


@dataclass(frozen=True)
class Axis:
    degrees: float
    counts: int
    standstill: bool
    state: str = "idle"
    fault: bool = False

    @property
    def still(self) -> bool:
        # the firmware's standstill flag and an idle state both: a passing overshoot is never still
        return self.standstill and self.state == "idle"


@dataclass(frozen=True)
class Telemetry:
    yaw: Axis
    pitch: Axis | None = None  # None: the firmware reports yaw only
    # when the gateway read the firmware line (its received_unix_ms): every line is stamped by the same
    # reader, so differences between stamps are the firmware's own spacing plus the gateway's read jitter,
    # free of the bus and queue delays in front of the scheduler. None: use the scheduler's receive time.
    line_ms: int | None = None

    @property
    def faulted(self) -> bool:
        return (
            self.yaw.fault
            or self.yaw.state == "fault"
            or (self.pitch is not None and (self.pitch.fault or self.pitch.state == "fault"))
        )


@dataclass(frozen=True)
class MotorEvent:
    kind: str
    command_id: str | None = None
    reason: str | None = None
    cause: str | None = None  # a rejection's registry.MotorRejectCause (older gateways send none)


@dataclass(frozen=True)
class CameraStatus:
    label: str
    online: bool
    spool_full: bool = False  # the camera-service's spool is at its quota: capture is held


@dataclass(frozen=True)
class FrameArrived:
    capture_id: str
    label: str


@dataclass(frozen=True)
class ControlRequest:
    request_id: str  # the request's envelope id
    data: Mapping[str, Any]  # fgc.control.set.v1 data


@dataclass(frozen=True)
class TimerFired:
    """The shell's wait for next_deadline() ran out."""


Input = Connected | RestoreState | Telemetry | MotorEvent | CameraStatus | FrameArrived | ControlRequest | TimerFired


# ---- outputs -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Publish:
    event_type: str
    data: dict[str, Any]


@dataclass(frozen=True)
class ErrorOut:
    code: str
    message: str
    fields: dict[str, Any] = field(default_factory=dict)  # extra fgc.error.v1 fields, e.g. capture_id


Output = Publish | ErrorOut


# ---- decoding of event data (already schema-valid) ------------------------------------------------
def _axis(d: Mapping[str, Any]) -> Axis:
    return Axis(
        degrees=float(d["degrees"]),
        counts=int(d["counts"]),
        standstill=bool(d["standstill"]),
        state=str(d["state"]),
        fault=bool(d["fault"]),
    )


def telemetry_from_data(data: Mapping[str, Any]) -> Telemetry:
    pitch = data.get("pitch")
    return Telemetry(
        yaw=_axis(data["yaw"]),
        pitch=_axis(pitch) if pitch is not None else None,
        line_ms=int(data["received_unix_ms"]) if "received_unix_ms" in data else None,
    )
