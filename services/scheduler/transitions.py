"""The scheduler's phases and its legal transitions, as data: (phase, trigger) -> next phase.

The core decides which trigger an input amounts to (the guards live there); it can only move along an
edge listed here, so the table below is the whole state diagram (rendered in docs/scheduler.md).
"""

from __future__ import annotations

from enum import Enum


class Phase(str, Enum):
    BOOT = "boot"  # waiting (<= restore_wait_s) for our own retained state; never published
    IDLE = "idle"  # not moving: waiting for the interval, for telemetry, or paused
    MOVING = "moving"  # a move is commanded; the axes are not (yet) still within tolerance
    SETTLING = "settling"  # both axes still within tolerance; waiting for settle_ms to pass
    TRIGGERING = "triggering"  # cameras triggered; waiting for a frame from every online camera
    FAULT = "fault"  # telemetry reports a motor fault; no moves until it clears
    HELD = "held"  # capture held by the rig itself (a camera's spool is full, the motor link is down)


class Trigger(str, Enum):
    BOOT_DONE = "boot_done"  # retained state applied, or none came in time
    MOVE = "move"  # a move command is published
    RETARGET = "retarget"  # a new move replaces the running one (mode/heading change)
    IN_TOLERANCE = "in_tolerance"  # both axes standstill and within settle_tolerance_deg
    LEFT_TOLERANCE = "left_tolerance"  # moved or drifted out again before settle_ms passed
    SETTLED = "settled"  # within tolerance continuously for settle_ms: trigger
    CAPTURED = "captured"  # a frame came from every camera expected (or none expected)
    TRIGGER_TIMEOUT = "trigger_timeout"  # some camera never answered within trigger_timeout_s
    MOVE_TIMEOUT = "move_timeout"  # no settle within move_timeout_s: STOP, skip the waypoint
    MOVE_REJECTED = "move_rejected"  # the gateway rejected our move: skip the waypoint
    PAUSE = "pause"  # active=false during a move: STOP, stay on the waypoint
    FAULT = "fault"  # an axis reports a fault
    FAULT_CLEARED = "fault_cleared"  # telemetry without a fault again
    HOLD = "hold"  # a hold reason appeared (spool_full from a camera, link_down from the gateway)
    RELEASE = "release"  # every hold reason cleared: capture resumes by itself


P, T = Phase, Trigger
_MOTION = (P.MOVING, P.SETTLING)

TRANSITIONS: dict[tuple[Phase, Trigger], Phase] = {
    (P.BOOT, T.BOOT_DONE): P.IDLE,
    (P.IDLE, T.MOVE): P.MOVING,
    (P.MOVING, T.IN_TOLERANCE): P.SETTLING,
    (P.SETTLING, T.LEFT_TOLERANCE): P.MOVING,
    (P.SETTLING, T.SETTLED): P.TRIGGERING,
    (P.TRIGGERING, T.CAPTURED): P.IDLE,
    (P.TRIGGERING, T.TRIGGER_TIMEOUT): P.IDLE,
    (P.IDLE, T.FAULT): P.FAULT,
    (P.FAULT, T.FAULT_CLEARED): P.IDLE,
    (P.IDLE, T.HOLD): P.HELD,
    (P.HELD, T.RELEASE): P.IDLE,
    **{(p, T.HOLD): P.HELD for p in _MOTION},
    **{(p, T.RETARGET): P.MOVING for p in _MOTION},
    **{(p, T.MOVE_TIMEOUT): P.IDLE for p in _MOTION},
    **{(p, T.MOVE_REJECTED): P.IDLE for p in _MOTION},
    **{(p, T.PAUSE): P.IDLE for p in _MOTION},
    **{(p, T.FAULT): P.FAULT for p in _MOTION},
}


class IllegalTransition(RuntimeError):
    """The core tried an edge that is not in TRANSITIONS: a bug, never caused by input."""


def next_phase(phase: Phase, trigger: Trigger) -> Phase:
    try:
        return TRANSITIONS[(phase, trigger)]
    except KeyError:
        raise IllegalTransition(f"no transition from {phase.value} on {trigger.value}") from None
