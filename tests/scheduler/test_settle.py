"""The settle window is completed by the line that completes it, whatever the jitter (injected clock)."""

from __future__ import annotations

import dataclasses
import random

import pytest

from scheduler.messages import Telemetry, telemetry_from_data
from scheduler.settle import LinePeriod, periods_needed, window_complete

from .harness import UNIX0, Harness, kinds, pubs, tel

TRIG = "fgc.camera.trigger.v1"
PERIOD_MS = 50  # 20 Hz telemetry, as config/sim.toml


def line(yaw: float, line_ms: float, still: bool = True) -> Telemetry:
    return dataclasses.replace(tel(yaw, 0.0, still=still), line_ms=round(line_ms))


def moving_then_still(
    h: Harness, still_lines: int, stamp_jitter_ms: list[float], bus_delay_ms: list[float], moving_lines: int = 20
) -> int | None:
    """Feed `moving_lines` lines of a move, then still lines in tolerance, one per period. Line k (of all)
    is stamped k*50 + stamp_jitter_ms[k] and reaches the core bus_delay_ms[k] after its nominal time.
    Returns the index among the still lines (0 = the first still one) of the line that triggered."""
    start = h.t
    for k in range(moving_lines + still_lines):
        still = k >= moving_lines
        h.t = start + (k * PERIOD_MS + bus_delay_ms[k]) / 1000.0
        out = h.feed(line(0.0 if still else 0.4, UNIX0 + k * PERIOD_MS + stamp_jitter_ms[k], still=still))
        if pubs(out, TRIG):
            return k - moving_lines
    return None


def test_the_line_that_completes_the_window_triggers_despite_adverse_jitter():
    # the worst case for a strict comparison: the window's first line read late, its last one early, and
    # both delivered with a different bus delay (145 ms of stamps, 144 ms of receive times for 150 ms)
    h = Harness(settle_ms=150)
    h.boot(telemetry=tel(5.0, 0.0))
    jitter = [0.0] * 20 + [3.0, 0.0, 0.0, -2.0, 0.0, 0.0]
    delay = [1.0] * 20 + [5.0, 2.0, 2.0, 1.0, 1.0, 1.0]
    assert moving_then_still(h, 6, jitter, delay) == 3  # first still line + 3 periods = 150 ms
    assert h.core.captures_total == 1


@pytest.mark.parametrize("seed", range(40))
def test_random_jitter_below_half_a_period_never_costs_a_line(seed):
    rnd = random.Random(seed)
    h = Harness(settle_ms=150)
    h.boot(telemetry=tel(5.0, 0.0))
    n = 26
    jitter = [rnd.uniform(-8.0, 8.0) for _ in range(n)]
    delay = [rnd.uniform(0.5, 15.0) for _ in range(n)]  # bus and queue delays in front of the core
    assert moving_then_still(h, 6, jitter, delay) == 3


def test_the_trigger_carries_the_completing_line_and_its_time():
    h = Harness(settle_ms=100)
    h.boot(telemetry=tel(5.0, 0.0))
    start = h.t
    for k in range(4):
        h.t = start + k * 0.05
        h.feed(line(0.4, UNIX0 + k * 50, still=False))
    h.t = start + 0.2
    assert kinds(h.feed(line(0.01, UNIX0 + 200))) == ["state:settling"]
    h.t = start + 0.25
    assert kinds(h.feed(line(0.02, UNIX0 + 250))) == []
    h.t = start + 0.3005
    out = h.feed(line(0.03, UNIX0 + 299))  # stamped a millisecond early: still the completing line
    assert kinds(out) == ["trigger", "state:idle"]
    assert pubs(out, TRIG)[0]["yaw_deg"] == 0.03
    assert pubs(out, TRIG)[0]["unix_ms"] == UNIX0 + round((h.t - 1000.0) * 1000)


def test_a_settle_time_between_line_periods_is_never_cut_short():
    # 160 ms at 50 ms lines: three periods are not enough, the fourth line completes it
    h = Harness(settle_ms=160)
    h.boot(telemetry=tel(5.0, 0.0))
    assert moving_then_still(h, 8, [0.0] * 28, [1.0] * 28) == 4


def test_a_line_stamped_before_the_previous_one_restarts_the_window():
    h = Harness(settle_ms=100)
    h.boot(telemetry=tel(5.0, 0.0))
    start = h.t
    for k in range(4):
        h.t = start + k * 0.05
        h.feed(line(0.4, UNIX0 + k * 50, still=False))
    h.t += 0.05
    h.feed(line(0.0, UNIX0 + 200))  # settling starts
    h.t += 0.05
    assert kinds(h.feed(line(0.0, UNIX0 + 100))) == []  # the wall clock stepped back: start again
    h.t += 0.05
    assert kinds(h.feed(line(0.0, UNIX0 + 150))) == []  # 50 ms since the restart
    h.t += 0.05
    assert kinds(h.feed(line(0.0, UNIX0 + 200))) == ["trigger", "state:idle"]


def test_before_the_line_period_is_known_the_plain_rule_applies():
    h = Harness(settle_ms=150)
    h.boot(telemetry=tel(5.0, 0.0))  # one line only: no period yet
    h.t += 0.05
    assert kinds(h.feed(line(0.0, UNIX0 + 50))) == ["state:settling"]
    h.t += 0.149
    assert kinds(h.feed(line(0.0, UNIX0 + 199))) == []  # 149 ms < 150 ms
    h.t += 0.05
    assert kinds(h.feed(line(0.0, UNIX0 + 249))) == ["trigger", "state:idle"]


def test_line_period_is_measured_over_the_run_of_lines_without_gaps_or_steps():
    p = LinePeriod(max_gap_ms=1000.0)
    for ms in (0, 53, 96, 152, 152, 250):  # jittered stamps, two lines read in one burst (152)
        p.observe(ms)
    assert p.period_ms == 50.0
    for ms in (5000, 5050, 5100, 5150):  # after a gap a new run starts
        p.observe(ms)
    assert p.period_ms == 50.0
    p.observe(4000)  # a step back: a new run, too short to trust
    assert p.period_ms is None
    for ms in range(4020, 4020 + 20 * 40, 20):
        p.observe(ms)
    assert p.period_ms == 20.0


def test_periods_needed_and_window_complete():
    assert periods_needed(150, 50) == 3
    assert periods_needed(150, 49.6) == 3  # the estimate of the period itself jitters
    assert periods_needed(160, 50) == 4
    assert periods_needed(10, 50) == 1  # a positive settle time needs at least a second line
    assert periods_needed(0, 50) == 0
    assert window_complete(0, 0, 50.0)
    assert window_complete(126, 150, 50.0) and not window_complete(124, 150, 50.0)
    assert window_complete(150, 150, None) and not window_complete(149.5, 150, None)


def test_telemetry_from_data_takes_the_gateways_line_stamp():
    axis = {"state": "idle", "counts": 0, "degrees": 0.0, "flags": 0, "standstill": True, "fault": False}
    assert telemetry_from_data({"yaw": axis, "received_unix_ms": 1234}).line_ms == 1234
    assert telemetry_from_data({"yaw": axis}).line_ms is None
