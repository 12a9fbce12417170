"""The scheduler's phases and its legal transitions, as data: (phase, trigger) -> next phase.

The core decides which trigger an input amounts to (the guards live there); it can only move along an
edge listed here, so the table below is the whole state diagram (rendered in docs/scheduler.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)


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


@dataclass(frozen=True)
class Edge:
    """One row of the state diagram: from any of `sources`, on `trigger`, to `target`; `when` says
    when the core takes it and what it publishes (**bold** in docs/scheduler.md, rendered from here)."""

    sources: tuple[Phase, ...]
    trigger: Trigger
    target: Phase
    when: str


# fmt: off
EDGES: tuple[Edge, ...] = (
    Edge((P.BOOT,), T.BOOT_DONE, P.IDLE,
         "our retained state arrived (applied), or `restore_wait_s` passed after the first connect"),
    Edge((P.IDLE,), T.MOVE, P.MOVING,
         "active, fresh telemetry, no fault, and `interval_s` since the last cycle ended (or a due-at-once flag): "
         "**motor move**"),
    Edge((P.MOVING,), T.IN_TOLERANCE, P.SETTLING,
         "a telemetry sample with both axes still (standstill flag and state `idle`) and within "
         "`settle_tolerance_deg`"),
    Edge((P.SETTLING,), T.LEFT_TOLERANCE, P.MOVING,
         "a sample that is not still or not within tolerance: the settle time starts over"),
    Edge((P.SETTLING,), T.SETTLED, P.TRIGGERING,
         "a sample within tolerance with `settle_ms` passed since the first one: **camera trigger**"),
    Edge((P.TRIGGERING,), T.CAPTURED, P.IDLE,
         "a frame for the capture id from every camera online at trigger time (at once when none): advance the grid"),
    Edge((P.TRIGGERING,), T.TRIGGER_TIMEOUT, P.IDLE,
         "`trigger_timeout_s` passed: **error `scheduler.trigger_timeout`** naming the missing labels; advance"),
    Edge(_MOTION, T.RETARGET, P.MOVING,
         "mode changed, or heading changed in code 1: **new motor move** at once"),
    Edge(_MOTION, T.MOVE_TIMEOUT, P.IDLE,
         "`move_timeout_s` since the move was commanded: **error `scheduler.move_timeout`**, **motor stop**; "
         "skip the waypoint"),
    Edge(_MOTION, T.MOVE_REJECTED, P.IDLE,
         "the gateway rejected the running move: **error `scheduler.move_rejected`** with its reason; "
         "skip the waypoint"),
    Edge(_MOTION, T.PAUSE, P.IDLE,
         "`active=false`: **motor stop**; the waypoint is kept; resume moves there at once"),
    Edge((P.IDLE, *_MOTION), T.FAULT, P.FAULT,
         "an axis reports a fault: **error `scheduler.motor_fault`**; no moves"),
    Edge((P.FAULT,), T.FAULT_CLEARED, P.IDLE,
         "a sample without a fault; the same waypoint is retried after `interval_s`"),
    Edge((P.IDLE, *_MOTION), T.HOLD, P.HELD,
         "a hold reason appeared (below): **error `scheduler.held`**; a running move gets **motor stop** and is "
         "taken again on release"),
    Edge((P.HELD,), T.RELEASE, P.IDLE,
         "every hold reason cleared: capture resumes by itself (a move interrupted by the hold at once, else after "
         "the interval); or an operator pause (`active=false`)"),
)
# fmt: on

TRANSITIONS: dict[tuple[Phase, Trigger], Phase] = {(p, e.trigger): e.target for e in EDGES for p in e.sources}


def render_table() -> str:
    """The transition table of docs/scheduler.md (markdown), one row an edge."""
    rows = ["| from | trigger | to | when / what is published |", "|---|---|---|---|"]
    for e in EDGES:
        sources = ", ".join(p.value for p in e.sources)
        rows.append(f"| {sources} | {e.trigger.value} | {e.target.value} | {e.when} |")
    return "\n".join(rows) + "\n"


class IllegalTransition(RuntimeError):
    """The core tried an edge that is not in TRANSITIONS: a bug, never caused by input."""


def next_phase(phase: Phase, trigger: Trigger) -> Phase:
    try:
        return TRANSITIONS[(phase, trigger)]
    except KeyError:
        raise IllegalTransition(f"no transition from {phase.value} on {trigger.value}") from None
