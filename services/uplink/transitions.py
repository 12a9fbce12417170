"""The states of one link to the site (PostgreSQL or S3) and its legal transitions, as data.

The shell decides which trigger an outcome amounts to (a connect that worked, a failure, a backoff
that ran out, an operator's pause); it can only move along an edge listed here, so the table below is
the whole state diagram (rendered in docs/fleet.md by `make generate`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)


class LinkState(str, Enum):
    CONNECTING = "connecting"  # opening the connection (and, for PostgreSQL, reading the site's cursors)
    UP = "up"  # shipping, or caught up and watching the store
    DOWN = "down"  # the last attempt failed: waiting out the backoff, nothing is lost meanwhile
    PAUSED = "paused"  # an operator paused the uplink (control/set uplink_active=false)
    STOPPED = "stopped"  # the service is stopping


class LinkTrigger(str, Enum):
    CONNECTED = "connected"  # the connection is open and answered
    FAILED = "failed"  # a connect, a batch or a PUT failed for the link's sake (not the data's)
    RETRY = "retry"  # the backoff ran out
    PAUSE = "pause"  # uplink_active=false
    RESUME = "resume"  # uplink_active=true
    STOP = "stop"  # the service stops


S, T = LinkState, LinkTrigger


@dataclass(frozen=True)
class Edge:
    sources: tuple[LinkState, ...]
    trigger: LinkTrigger
    target: LinkState
    when: str


# fmt: off
EDGES: tuple[Edge, ...] = (
    Edge((S.CONNECTING,), T.CONNECTED, S.UP,
         "connected (PostgreSQL: the site's cursors read): ship from them, in store order"),
    Edge((S.CONNECTING, S.UP), T.FAILED, S.DOWN,
         "a connect, a batch's transaction or a PUT failed for the link: **error `uplink.link_down`** once; "
         "the batch's transaction rolled back, the object is retried; backoff doubles up to `retry_max_s`"),
    Edge((S.DOWN,), T.RETRY, S.CONNECTING,
         "the backoff ran out: connect again"),
    Edge((S.CONNECTING, S.UP, S.DOWN), T.PAUSE, S.PAUSED,
         "`uplink_active=false`: the running batch or PUT finishes, nothing new starts; **control result**"),
    Edge((S.PAUSED,), T.RESUME, S.CONNECTING,
         "`uplink_active=true`: connect again; **control result**"),
    Edge((S.CONNECTING, S.UP, S.DOWN, S.PAUSED), T.STOP, S.STOPPED,
         "the service stops (SIGTERM): the running transaction commits or rolls back, nothing is half-done"),
)
# fmt: on

TRANSITIONS: dict[tuple[LinkState, LinkTrigger], LinkState] = {
    (s, e.trigger): e.target for e in EDGES for s in e.sources
}


class IllegalTransition(RuntimeError):
    """The shell tried an edge that is not in TRANSITIONS: a bug, never caused by input."""


def next_state(state: LinkState, trigger: LinkTrigger) -> LinkState:
    try:
        return TRANSITIONS[(state, trigger)]
    except KeyError:
        raise IllegalTransition(f"no transition from {state.value} on {trigger.value}") from None


def render_table() -> str:
    """docs/fleet.md's link-state table (markdown), one row an edge."""
    rows = ["| from | trigger | to | when / what is published |", "|---|---|---|---|"]
    for e in EDGES:
        rows.append(f"| {', '.join(s.value for s in e.sources)} | {e.trigger.value} | {e.target.value} | {e.when} |")
    return "\n".join(rows) + "\n"
