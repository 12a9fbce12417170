"""`make fleet-faults`: issue 20's seven scenarios, one row of the fleet's table each (tests/fleet/rig.py,
the fault ledger's fleet rows): events on the rig vs at the site by id, objects by sha256, lost, doubled,
drain time. Every row: 0 lost, 0 doubled. FGC_FAULTS=full: the link stays down 10 minutes (else 15 s)."""

from __future__ import annotations

import os
import time

import pytest

from tests.harness.wait import wait_until

from .conftest import ROWS
from .rig import FleetRig, objects_readable, power_cycle, rig_snapshot, tally, wait_shipped

FULL = os.environ.get("FGC_FAULTS", "") == "full"
OUTAGE_S = 600.0 if FULL else 15.0
WARMUP = 3

pytestmark = [pytest.mark.integration, pytest.mark.timeout(2400 if FULL else 900)]


def settle(scenario: str, r: FleetRig, note: str = "") -> None:
    """Drain the rig (no new captures), then wait for the site to hold all of it; one row of the table."""
    r.drain()
    upto, _ = rig_snapshot(r)
    t0 = time.monotonic()
    wait_shipped(r, upto, timeout=600 if FULL else 300)
    row = tally(scenario, r, upto, note)
    row.drain_s = time.monotonic() - t0
    ROWS.append(row)
    assert row.lost == 0 and row.doubled == 0, "\n".join(row.details[:30])
    assert row.events_rig > 0 and row.images_rig > 0


def site_progress(r: FleetRig) -> int:
    import psycopg

    with psycopg.connect(r.site.pg.owner_dsn()) as conn:
        got = conn.execute("SELECT coalesce(sum(last_pos), 0) FROM uplink_progress WHERE rig = %s", (r.rig,)).fetchone()
    return int(got[0])


def test_1_link_down_while_the_rig_captures_then_back(fleet):
    r = fleet("rigF1", 0).start()
    r.wait_captures(WARMUP, timeout=180)
    r.link(False)
    time.sleep(OUTAGE_S)  # the fault under test: the link stays down while the rig captures
    r.link(True)
    settle("1 link down, then back", r, f"down {OUTAGE_S:.0f} s")


def test_2_postgresql_sigkill_mid_batch(fleet, site):
    r = fleet("rigF2", 0, uplink={"batch_max": 200}).start()
    r.wait_captures(WARMUP, timeout=180)
    r.pg_proxy.enable(False)  # a backlog to ship in many batches
    r.wait_captures(WARMUP + 2, timeout=180)  # the backlog grows
    before = site_progress(r)
    r.pg_proxy.enable(True)
    wait_until(lambda: site_progress(r) > before, 60, "the backlog's first batches at the site", interval=0.05)
    site.pg.kill()  # mid-backlog: a batch is in flight
    site.pg.start()
    settle("2 PostgreSQL SIGKILL mid-batch", r, "restarted at once")


def test_3_one_volume_server_lost_for_good(fleet, site):
    r = fleet("rigF3", 1).start()
    r.wait_captures(WARMUP, timeout=180)
    wait_until(lambda: not objects_readable(r) and tally("w", r).images_site > 0, 120, "some objects at the site")
    site.weed.kill("volume0")  # for good: never restarted
    r.wait_captures(WARMUP + 2, timeout=180)
    settle("3 a volume server lost for good", r, "replication 001 on 3 servers")
    assert objects_readable(r) == []  # every object read back, sha256 equal


def test_4_the_uplink_killed_mid_upload_repeatedly(fleet):
    r = fleet("rigF4", 0, uplink={"bandwidth_bytes_s": 200_000, "burst_bytes": 16_384}).start()
    r.wait_captures(WARMUP + 3, timeout=180)
    assert r.stack is not None
    for _ in range(4):
        time.sleep(2.0)  # the fault under test: killed every 2 s while it uploads under a cap
        r.stack.kill("uplink")
        r.start_uplink()
    settle("4 the uplink SIGKILLed mid-upload, 4 times", r, "200 kB/s cap")


def test_5_the_whole_rig_power_cycled_during_a_backlog(fleet):
    r = fleet("rigF5", 1).start()
    r.wait_captures(WARMUP, timeout=180)
    r.link(False)
    r.wait_captures(WARMUP + 2, timeout=180)  # a backlog
    before = site_progress(r)
    r.link(True)
    wait_until(lambda: site_progress(r) > before, 60, "shipping the backlog has begun", interval=0.05)
    power_cycle(r)
    r.wait_captures(WARMUP + 4, timeout=240)
    settle("5 rig power-cycled during a backlog", r, "every process SIGKILLed")


def test_6_a_slow_lossy_link(fleet):
    r = fleet("rigF6", 0).start()
    for p in (r.pg_proxy, r.s3_proxy):
        p.toxic("latency", "latency", latency=300, jitter=100)
        p.toxic("bandwidth", "bandwidth", rate=128)  # KB/s
        p.toxic("reset", "limit_data", stream="upstream", bytes=200_000)  # a connection cut mid-transfer
    r.wait_captures(WARMUP + 2, timeout=240)
    time.sleep(10.0)  # the fault under test: the cuts land mid-transfer while the backlog ships
    for p in (r.pg_proxy, r.s3_proxy):
        p.clear()
    settle("6 slow lossy link", r, "300 ms, 128 KB/s, cut every 200 kB")


def test_7_two_rigs_offline_one_back_first(fleet):
    a, b = fleet("rigF7a", 0), fleet("rigF7b", 1)
    a.start()
    b.start()
    a.wait_captures(WARMUP, timeout=180)
    b.wait_captures(WARMUP, timeout=180)
    a.link(False)
    b.link(False)
    a.wait_captures(WARMUP + 2, timeout=180)
    a.link(True)  # a first; b still offline while a drains
    settle("7 two offline, this one back first", a)
    b.link(True)
    settle("7 two offline, this one back second", b)
