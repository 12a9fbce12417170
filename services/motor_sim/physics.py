"""The simulated firmware's physics: two axes in encoder counts, trapezoid motion (pure, injected clock).

Each axis is velocity- and acceleration-limited. A MOVE first drives past the target by
overshoot_counts, stops, and settles back onto it, so settle detection downstream sees a real
overshoot. Reported counts carry seeded encoder noise while the axis moves; the standstill flag is
set only after the axis has been still for standstill_ms. Soft limits refuse a MOVE outside them.
`Firmware` turns protocol commands into replies and produces the ST status on request.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from firmware_protocol import AxisState, AxisStatus, Command, Flags, Reply, Status

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

MAX_STEP_S = 0.005  # a long gap between steps is integrated in slices this short


@dataclass(frozen=True)
class AxisParams:
    max_speed_counts_s: float
    accel_counts_s2: float
    min_counts: int
    max_counts: int
    overshoot_counts: int = 0
    noise_counts: int = 0
    standstill_ms: int = 50
    start_counts: int = 0


@dataclass
class AxisSim:
    name: str
    p: AxisParams
    pos: float = 0.0  # true position, counts
    vel: float = 0.0  # counts/s
    target: float = 0.0  # the final target of the current motion
    goals: list[float] = field(default_factory=list)  # waypoints still to reach (overshoot, target)
    homing: bool = False
    homed: bool = False
    fault: bool = False
    still_since: float | None = 0.0  # clock time the axis last came to rest, None while moving

    def __post_init__(self) -> None:
        self.pos = float(self.p.start_counts)
        self.target = self.pos

    # ---- commands ---------------------------------------------------------------------------
    def move(self, target: int, now: float) -> None:
        direction = 1.0 if target > self.pos else -1.0 if target < self.pos else 0.0
        over = target + direction * self.p.overshoot_counts
        over = min(max(over, self.p.min_counts), self.p.max_counts)  # never overshoot into a limit
        self.target = float(target)
        self.goals = [over, float(target)] if over != target else [float(target)]
        self.homing = False

    def home(self, now: float) -> None:
        self.move(0, now)
        self.homing = True

    def stop(self, now: float) -> None:
        """Decelerate at the acceleration limit and stay where that ends."""
        a = self.p.accel_counts_s2
        stop_at = self.pos + math.copysign(self.vel * self.vel / (2 * a), self.vel) if self.vel else self.pos
        self.target = stop_at
        self.goals = [stop_at] if self.vel else []
        self.homing = False
        if not self.goals and self.still_since is None:
            self.still_since = now  # stopped between two waypoints: at rest from now on

    # ---- time -------------------------------------------------------------------------------
    def step(self, dt: float, now: float) -> None:
        if not self.goals:
            self.vel = 0.0
            return
        goal = self.goals[0]
        a, vmax = self.p.accel_counts_s2, self.p.max_speed_counts_s
        d = goal - self.pos
        v_des = (
            math.copysign(min(vmax, _stoppable_speed(abs(d), self.vel * math.copysign(1.0, d), a, dt)), d) if d else 0.0
        )
        dv = max(-a * dt, min(a * dt, v_des - self.vel))
        v_new = self.vel + dv
        step = (self.vel + v_new) / 2 * dt
        if abs(d) <= abs(step) + 1e-9 and abs(v_new) <= a * dt + 1e-9:
            # reaches the goal with a speed it can shed within this step: land on it
            self.pos, self.vel = goal, 0.0
            self.goals.pop(0)
            if not self.goals:
                self.still_since = now
                if self.homing:
                    self.homing, self.homed = False, True
            return
        self.pos += step
        self.vel = v_new
        self.still_since = None

    # ---- what the firmware reports ----------------------------------------------------------
    @property
    def moving(self) -> bool:
        return bool(self.goals)

    def state(self) -> AxisState:
        if self.fault:
            return AxisState.FAULT
        if self.homing:
            return AxisState.HOMING
        return AxisState.MOVING if self.moving else AxisState.IDLE

    def flags(self, now: float) -> int:
        f = 0
        if self.still_since is not None and not self.moving and (now - self.still_since) * 1000 >= self.p.standstill_ms:
            f |= Flags.STANDSTILL
        if self.pos <= self.p.min_counts:
            f |= Flags.LIMIT_LOW
        if self.pos >= self.p.max_counts:
            f |= Flags.LIMIT_HIGH
        if self.fault:
            f |= Flags.FAULT
        if self.homed:
            f |= Flags.HOMED
        return int(f)

    def encoder(self, rng: random.Random) -> int:
        counts = round(self.pos)
        if self.moving and self.p.noise_counts:
            counts += rng.randint(-self.p.noise_counts, self.p.noise_counts)
        return counts


def _stoppable_speed(dist: float, v_toward: float, a: float, dt: float) -> float:
    """The highest speed to end this step with so the axis can still brake to rest at the goal.

    Solves v**2 / (2a) = dist - (v_toward + v) * dt / 2 for v: the remaining distance after this
    step (trapezoid integration) must cover the braking distance from v, so the goal is not passed.
    """
    rest = dist - v_toward * dt / 2
    if rest <= 0:
        return 0.0
    h = a * dt / 2
    return -h + math.sqrt(h * h + 2 * a * rest)


class Firmware:
    """The emulated board: command -> reply, clock -> motion, status on request."""

    def __init__(
        self, yaw: AxisParams, pitch: AxisParams, *, seed: int = 1, report_pitch: bool = True, now: float = 0.0
    ):
        self.yaw = AxisSim("yaw", yaw)
        self.pitch = AxisSim("pitch", pitch)
        self.yaw.still_since = self.pitch.still_since = now - 3600.0  # powered up long ago: at rest
        self.rng = random.Random(seed)
        self.report_pitch = report_pitch
        self.now = now

    @property
    def axes(self) -> tuple[AxisSim, AxisSim]:
        return self.yaw, self.pitch

    def advance(self, now: float) -> None:
        """Integrate motion up to clock time `now` in slices of at most MAX_STEP_S."""
        while self.now < now:
            dt = min(MAX_STEP_S, now - self.now)
            self.now += dt
            for ax in self.axes:
                ax.step(dt, self.now)

    def handle(self, cmd: Command, now: float) -> Reply:
        self.advance(now)
        if cmd.verb == "STOP":
            for ax in self.axes:
                ax.stop(now)
            return Reply("STOP", True)
        faulted = [ax.name for ax in self.axes if ax.fault]
        if faulted:
            return Reply(cmd.verb, False, f"fault on {','.join(faulted)}")
        if cmd.verb == "HOME":
            for ax in self.axes:
                ax.home(now)
            return Reply("HOME", True)
        if cmd.verb == "MOVE":
            assert cmd.yaw is not None and cmd.pitch is not None
            for ax, t in ((self.yaw, cmd.yaw), (self.pitch, cmd.pitch)):
                if not ax.p.min_counts <= t <= ax.p.max_counts:
                    return Reply(
                        "MOVE", False, f"{ax.name} target {t} outside limits [{ax.p.min_counts},{ax.p.max_counts}]"
                    )
            self.yaw.move(cmd.yaw, now)
            self.pitch.move(cmd.pitch, now)
            return Reply("MOVE", True)
        return Reply(cmd.verb, False, "unknown command")

    def set_fault(self, axis: str, on: bool, now: float) -> None:
        """The fault switch: a faulted axis stops at once (a real drive disables) and refuses moves."""
        self.advance(now)
        ax = self.yaw if axis == "yaw" else self.pitch
        ax.fault = on
        if on:
            ax.goals, ax.vel, ax.homing = [], 0.0, False
            ax.target = ax.pos
            if ax.still_since is None:
                ax.still_since = now

    def status(self, now: float) -> Status:
        self.advance(now)

        def one(ax: AxisSim) -> AxisStatus:
            return AxisStatus(ax.state(), ax.encoder(self.rng), ax.flags(self.now))

        return Status(one(self.yaw), one(self.pitch) if self.report_pitch else None)
