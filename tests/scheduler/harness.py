"""A driver for the pure scheduler core: an injected clock, counted ids, schema checks on every output."""

from __future__ import annotations

import itertools
from typing import Any

from fgc_common.schemas import store
from scheduler.config import SchedulerSettings
from scheduler.core import SchedulerCore
from scheduler.messages import Axis, Connected, ErrorOut, Publish, RestoreState, Telemetry, TimerFired

T0 = 1000.0
UNIX0 = 1_800_000_000_000

DEFAULTS: dict[str, Any] = dict(
    interval_s=2.0,
    settle_tolerance_deg=0.05,
    settle_ms=150,
    move_timeout_s=15.0,
    trigger_timeout_s=5.0,
    restore_wait_s=2.0,
    telemetry_gap_s=1.0,
)


def tel(
    yaw: float, pitch: float | None = 0.0, still: bool = True, fault: bool = False, pitch_still: bool | None = None
) -> Telemetry:
    def axis(deg: float, s: bool) -> Axis:
        return Axis(degrees=deg, counts=round(deg * 100), standstill=s, state="idle" if s else "moving", fault=fault)

    return Telemetry(
        yaw=axis(yaw, still),
        pitch=None if pitch is None else axis(pitch, still if pitch_still is None else pitch_still),
    )


class Harness:
    def __init__(self, grid: dict[str, Any] | None = None, **cfg: Any):
        """grid: the [scheduler.grid] table (default yaw 0, 10, 20 at pitch 0); cfg: [scheduler] keys."""
        settings = SchedulerSettings(
            grid=grid or {"yaw_deg": [0.0, 10.0, 20.0], "pitch_deg": [0.0]}, **{**DEFAULTS, **cfg}
        )
        self._ids = itertools.count(1)
        self.core = SchedulerCore(settings, new_id=lambda: f"id{next(self._ids)}")
        self.grid = self.core.grid
        self.t = T0
        self.log: list[Publish | ErrorOut] = []

    @property
    def phase(self) -> str:
        return self.core.phase.value

    def feed(self, msg: Any, dt: float = 0.0) -> list[Publish | ErrorOut]:
        self.t += dt
        out = self.core.handle(msg, self.t, UNIX0 + int(round((self.t - T0) * 1000)))
        for o in out:  # contract: everything the core asks to publish validates against its schema
            if isinstance(o, Publish):
                store().validate_data(o.event_type, o.data)
            else:
                store().validate_data(
                    "fgc.error.v1", {"service": "scheduler", "code": o.code, "message": o.message, **o.fields}
                )
        self.log.extend(out)
        return out

    def fire(self) -> list[Publish | ErrorOut]:
        """Advance the clock to the core's next deadline and fire the timer."""
        deadline = self.core.next_deadline()
        assert deadline is not None, "no deadline pending"
        self.t = max(self.t, deadline)
        return self.feed(TimerFired())

    def boot(self, restore: dict | None = None, telemetry: Telemetry | None = None) -> list:
        """Connect, optionally restore, and (with telemetry) reach the first move."""
        out = self.feed(Connected())
        if restore is not None:
            out += self.feed(RestoreState(restore))
        else:
            out += self.fire()
        if telemetry is not None:
            out += self.feed(telemetry)
        return out

    def settle_at(self, yaw: float, pitch: float | None = 0.0) -> list:
        """Telemetry still at (yaw, pitch) until settle_ms has passed."""
        out = self.feed(tel(yaw, pitch), dt=0.05)
        out += self.feed(tel(yaw, pitch), dt=self.core.cfg.settle_ms / 1000.0)
        return out


def pubs(out: list, event_type: str) -> list[dict]:
    return [o.data for o in out if isinstance(o, Publish) and o.event_type == event_type]


def errors(out: list) -> list[ErrorOut]:
    return [o for o in out if isinstance(o, ErrorOut)]


def moves(out: list) -> list[dict]:
    return [d for d in pubs(out, "fgc.motor.cmd.v1") if d["action"] == "move"]


def kinds(out: list) -> list[str]:
    """A compact trace: motor actions, triggers, states (by phase), results, error codes."""
    trace = []
    for o in out:
        if isinstance(o, ErrorOut):
            trace.append(f"error:{o.code}")
        elif o.event_type == "fgc.motor.cmd.v1":
            trace.append(f"motor:{o.data['action']}")
        elif o.event_type == "fgc.camera.trigger.v1":
            trace.append("trigger")
        elif o.event_type == "fgc.scheduler.state.v1":
            trace.append(f"state:{o.data['phase']}")
        elif o.event_type == "fgc.control.result.v1":
            trace.append(f"result:{'ok' if o.data['accepted'] else 'rejected'}")
    return trace
