"""The uplink's link-state table: every edge is taken by some scenario, and nothing outside it is possible."""

from __future__ import annotations

import pytest

from uplink.links import Link
from uplink.pacing import Backoff
from uplink.transitions import EDGES, TRANSITIONS, IllegalTransition, LinkState, LinkTrigger, next_state

S, T = LinkState, LinkTrigger

# scenarios a link lives through, as trigger sequences from CONNECTING
SCENARIOS = {
    "healthy": [T.CONNECTED, T.STOP],
    "outage and back": [T.CONNECTED, T.FAILED, T.RETRY, T.FAILED, T.RETRY, T.CONNECTED],
    "site never answered": [T.FAILED, T.RETRY, T.CONNECTED],
    "paused while up": [T.CONNECTED, T.PAUSE, T.RESUME, T.CONNECTED],
    "paused while connecting": [T.PAUSE, T.STOP],
    "paused while down": [T.FAILED, T.PAUSE, T.RESUME, T.FAILED, T.STOP],
    "stop while connecting": [T.STOP],
    "stop while up": [T.CONNECTED, T.STOP],
}


def walk(triggers):
    link = Link("postgres", Backoff(1.0, 8.0))
    for trig in triggers:
        if trig is T.FAILED:
            link.failed("x", 0.0)
        elif trig is T.CONNECTED:
            link.up()
        else:
            link.fire(trig)
    return link


def test_every_edge_of_the_table_is_taken_by_a_scenario():
    taken = set()
    for triggers in SCENARIOS.values():
        taken |= {(a, t) for a, t, _ in walk(triggers).transitions}
    assert taken == set(TRANSITIONS), f"edges no scenario takes: {set(TRANSITIONS) - taken}"


@pytest.mark.parametrize("state", list(S))
@pytest.mark.parametrize("trigger", list(T))
def test_a_pair_outside_the_table_is_refused(state, trigger):
    if (state, trigger) in TRANSITIONS:
        assert next_state(state, trigger) == TRANSITIONS[(state, trigger)]
    else:
        with pytest.raises(IllegalTransition):
            next_state(state, trigger)


def test_stopped_is_final_and_every_state_can_stop():
    assert not [k for k in TRANSITIONS if k[0] is S.STOPPED]
    assert all((s, T.STOP) in TRANSITIONS for s in S if s is not S.STOPPED)
    assert {e.target for e in EDGES} | {S.CONNECTING} == set(S)


def test_backoff_doubles_to_its_maximum_and_resets_on_success():
    link = Link("s3", Backoff(1.0, 4.0))
    waits = []
    for now in (0.0, 10.0, 20.0, 30.0):
        link.failed("down", now)
        waits.append(link.retry_at - now)
        assert not link.due(now)  # still waiting out the backoff
        assert link.due(link.retry_at)  # RETRY: connecting again
    assert waits == [1.0, 2.0, 4.0, 4.0]
    link.up()
    link.failed("again", 100.0)
    assert link.retry_at == 101.0
