"""The scan grid: waypoints from lists or {start, stop, step} ranges, serpentine order, ping-pong walk.

Order (documented in docs/scheduler.md): pitch is the outer loop, yaw the inner loop, and every other
pitch row runs yaw backwards (serpentine), so consecutive waypoints are neighbours and the gimbal never
swings back across the whole yaw span between rows. The walk ping-pongs over that sequence:
0, 1, ..., N-1, N-2, ..., 1, 0, 1, ... — an end point is never visited twice in a row.
Pure code: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

MAX_AXIS_POINTS = 3600  # per axis; a typo in a step (0.0001) must fail at start, not eat memory


@dataclass(frozen=True)
class Waypoint:
    yaw_deg: float
    pitch_deg: float


def expand_range(start: float, stop: float, step: float) -> list[float]:
    """start, start+step, ... up to and including stop (within a millionth of a step).

    A step of the wrong sign for start->stop is an error, as is a zero or non-finite step.
    """
    for name, v in (("start", start), ("stop", stop), ("step", step)):
        if not math.isfinite(v):
            raise ValueError(f"range {name} must be a finite number (got {v!r})")
    if step == 0:
        raise ValueError("range step must not be 0")
    if start != stop and (stop - start) * step < 0:
        raise ValueError(f"range step {step} does not lead from {start} to {stop}")
    count = int(math.floor((stop - start) / step + 1e-6)) + 1
    if count > MAX_AXIS_POINTS:
        raise ValueError(f"range {start}..{stop} step {step} has {count} points (max {MAX_AXIS_POINTS})")
    # multiply rather than accumulate so 0.1-steps do not drift
    return [round(start + i * step, 9) for i in range(count)]


def axis_values(spec: Sequence[float] | dict[str, float]) -> list[float]:
    """A list of degrees as given, or a {start, stop, step} mapping expanded."""
    if isinstance(spec, dict):
        return expand_range(float(spec["start"]), float(spec["stop"]), float(spec["step"]))
    values = [float(v) for v in spec]
    if not values:
        raise ValueError("axis list must not be empty")
    if len(values) > MAX_AXIS_POINTS:
        raise ValueError(f"axis list has {len(values)} points (max {MAX_AXIS_POINTS})")
    bad = [v for v in values if not math.isfinite(v)]
    if bad:
        raise ValueError(f"axis values must be finite (got {bad[0]!r})")
    return values


class Grid:
    """An ordered, immutable list of waypoints and the ping-pong step over it."""

    def __init__(self, yaw_deg: Sequence[float], pitch_deg: Sequence[float]):
        if not yaw_deg or not pitch_deg:
            raise ValueError("grid needs at least one yaw and one pitch value")
        points: list[Waypoint] = []
        for row, pitch in enumerate(pitch_deg):
            yaws = list(yaw_deg) if row % 2 == 0 else list(reversed(yaw_deg))
            points.extend(Waypoint(y, pitch) for y in yaws)
        self.points: tuple[Waypoint, ...] = tuple(points)

    @classmethod
    def from_spec(cls, yaw: Sequence[float] | dict[str, float], pitch: Sequence[float] | dict[str, float]) -> Grid:
        return cls(axis_values(yaw), axis_values(pitch))

    def __len__(self) -> int:
        return len(self.points)

    def __getitem__(self, index: int) -> Waypoint:
        return self.points[index]

    def advance(self, index: int, direction: int) -> tuple[int, int]:
        """(next index, next direction) of the ping-pong walk; a one-point grid stays put."""
        n = len(self.points)
        if n == 1:
            return 0, direction
        nxt = index + direction
        if nxt < 0 or nxt >= n:
            direction = -direction
            nxt = index + direction
        return nxt, direction
