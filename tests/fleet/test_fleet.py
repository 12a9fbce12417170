"""`make test-fleet`: two simulated rigs ship to one real site through toxiproxy, through a link cut, a
PostgreSQL SIGKILL and an uplink SIGKILL; every event (by id) and every object (by sha256) arrives once."""

from __future__ import annotations

import time

import pytest

from tests.faults.rig import SIZE
from tests.harness.wait import wait_until

from .conftest import ROWS
from .rig import rig_snapshot, tally, wait_shipped

pytestmark = [pytest.mark.integration, pytest.mark.timeout(900)]


def drained_snapshot(r) -> dict[str, int]:
    r.drain()
    ids, _ = rig_snapshot(r)
    return ids


def test_two_rigs_through_a_link_cut_a_database_kill_and_an_uplink_kill(fleet, site):
    a, b = fleet("rigA", 0), fleet("rigB", 1)
    a.start()
    b.start()
    a.wait_captures(SIZE.warmup, timeout=180)
    b.wait_captures(SIZE.warmup, timeout=180)

    a.link(False)  # rigA offline while it captures
    a.wait_captures(SIZE.warmup + 2, timeout=180)
    a.link(True)

    site.pg.kill()  # the site's database dies under both uplinks
    time.sleep(1.0)  # the fault under test: the database stays dead for a second
    site.pg.start()

    assert b.stack is not None
    b.stack.kill("uplink")  # rigB's uplink dies mid-upload
    b.wait_captures(SIZE.warmup + 2, timeout=180)
    b.start_uplink()

    for r, note in ((a, "link cut; PostgreSQL SIGKILL"), (b, "PostgreSQL SIGKILL; uplink SIGKILL")):
        upto = drained_snapshot(r)
        t0 = time.monotonic()
        wait_shipped(r, upto, timeout=240)
        row = tally("test-fleet", r, upto, note)
        row.drain_s = time.monotonic() - t0
        ROWS.append(row)
        assert row.lost == 0 and row.doubled == 0, "\n".join(row.details[:30])
        assert row.events_rig > 0 and row.images_rig > 0

    # the state event says so too: nothing left, both links up
    def caught_up(r) -> bool:
        states = [m.data for m in r.probe.of_type("fgc.uplink.state.v1")]
        return (
            bool(states) and states[-1]["lag"]["images"] == 0 and states[-1]["links"] == {"postgres": "up", "s3": "up"}
        )

    for r in (a, b):
        wait_until(lambda: caught_up(r), 60, f"{r.rig}'s uplink state: caught up")
