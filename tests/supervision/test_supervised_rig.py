"""`make run`'s supervisor with the whole simulated rig: a crash restarts one process, not the rig.

The broker and then each process in turn is SIGKILLed: it comes back (a new pid, RUNNING), every other
program keeps its pid, and captures continue (new .jxl files and CamEvents after each kill). The
recorder holds every event the probe saw, exactly once, and its catalog lists captures from before
the first kill and after the last. Ctrl-C and SIGTERM of the supervisor stop the services, then the
simulators, then the broker, each with exit status 0 within its grace period, leave no process behind
and no ERROR line in any log.
"""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import pytest

from fgc_common import registry
from recorder.classify import time_ms_of
from tests.camera_service.conftest import BINARY
from tests.harness.bus_probe import Probe
from tests.harness.fake_cameras import gvcp_discover, skip_reason
from tests.supervision.rig import OPTIONAL, PROGRAMS, SERVICES, SIMULATORS, SupervisedRig, wait_until

pytestmark = [pytest.mark.integration]

# the order is deliberate (the recorder early: commands it misses while down expire after 5 s); that
# it names every program of the roster is checked, so a new program cannot be left out
KILL_ORDER = (
    "broker",
    "camera_service",
    "encoder_worker",
    "recorder",
    "scheduler",
    "motor_gateway",
    "dashboard",
    "motor_sim",
    "cameras",
)


def test_the_kill_order_is_the_roster():
    assert sorted(KILL_ORDER) == sorted(PROGRAMS)


FAST = {"scheduler": {"interval_s": 0.5, "settle_ms": 100, "restore_wait_s": 0.5}}
RUNNING = PROGRAMS
ERROR_LINE = re.compile(r"\b(ERROR|CRITICAL|CRIT|Traceback)\b")


@pytest.fixture
def rig(tmp_path: Path):
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built (make build)")
    made: list[SupervisedRig] = []

    def make(**overrides) -> SupervisedRig:
        r = SupervisedRig(tmp_path, **overrides)
        made.append(r)  # before start: a start that fails half way is cleaned up too
        return r.start()

    yield make
    for r in made:
        r.cleanup()


def stored(probe: Probe, after_ms: int = 0) -> list[dict]:
    return [m.data for m in probe.of_type("fgc.image.stored.v1") if m.data["unix_ms"] > after_ms]


def recorded_ids(rig: SupervisedRig) -> set[str]:
    """The ids of every event in the recorder's store (read-only, while it runs)."""
    from recorder import query

    conn = query.connect(rig.run_dir / "events.sqlite")
    try:
        return {e.id for e in query.iter_events(conn)}
    finally:
        conn.close()


def jxl_files(rig: SupervisedRig) -> set[Path]:
    return set(rig.data.glob("*/*.jxl"))


def wait_for_captures(rig: SupervisedRig, probe: Probe, after_ms: int, files_before: set[Path], what: str) -> None:
    """A whole capture (four CamEvents) taken after after_ms, and new .jxl files on disk."""
    probe.wait_for(lambda _: len(stored(probe, after_ms)) >= 4, timeout=120, what=f"captures {what}")
    wait_until(lambda: jxl_files(rig) - files_before, 30, f"new .jxl files {what}")


def stop_and_check(rig: SupervisedRig, sig: int) -> None:
    """The orderly stop: exit 0, services before simulators before the broker, all exit 0 in time,
    nothing left running, no error lines from the stop."""
    sizes = {p: len(rig.log(p)) for p in (*PROGRAMS, "supervisord")}
    assert rig.signal(sig) == 0, rig.terminal.read_text()[-3000:]
    stop_log = rig.log("supervisord")[sizes["supervisord"] :]
    stopped = re.findall(r"stopped: (\w+) \((.*?)\)", stop_log)
    names = [n for n, _ in stopped]
    assert set(RUNNING) <= set(names), stop_log
    assert all(how == "exit status 0" for n, how in stopped if n in RUNNING), stopped
    assert "SIGKILL" not in stop_log, stop_log  # nobody needed more than the grace period
    last_service = max(names.index(n) for n in SERVICES if n in RUNNING)
    assert all(names.index(n) > last_service for n in SIMULATORS), names
    assert names.index("broker") > max(names.index(n) for n in SIMULATORS), names
    for program in RUNNING:
        tail = rig.log(program)[sizes[program] :]
        bad = [line for line in tail.splitlines() if ERROR_LINE.search(line)]
        assert not bad, f"{program} logged errors while stopping: {bad}"
    assert not rig.left_behind(), f"processes left behind: {rig.left_behind()}"
    assert not any(gvcp_discover(a) for a in rig.cameras), "a fake camera still answers"
    assert not (rig.run_dir / "supervisor.sock").exists() or not rig.left_behind()


@pytest.mark.timeout(900)
def test_each_process_killed_comes_back_alone_and_captures_continue(rig, tmp_path: Path):
    r = rig(**FAST)
    probe = r.probe()
    try:
        online = probe.wait_type(
            "fgc.service.status.v1",
            timeout=90,
            where=lambda m: m.topic == "fgc/rig1/recorder/status" and m.data["state"] == "online",
        )
        window_from = online[0].at  # from here on the recorder's persistent session misses nothing
        r.wait_running(list(RUNNING))
        wait_for_captures(r, probe, 0, set(), "at start")
        first_kill_ms = int(time.time() * 1000)
        after_kill: dict[str, set[str]] = {}  # capture ids stored after each kill
        kills: dict[str, int] = {}  # unix ms of each kill

        for target in KILL_ORDER:
            before = r.pids(list(RUNNING))
            files = jxl_files(r)
            killed_ms = int(time.time() * 1000)
            kills[target] = killed_ms
            os.kill(before[target], signal.SIGKILL)
            infos = wait_until(
                lambda: (lambda i: i if i[target]["pid"] not in (0, before[target]) else None)(r.infos()),
                60,
                f"{target} restarted",
            )
            r.wait_running([target])
            wait_for_captures(r, probe, killed_ms, files, f"after killing {target}")
            infos = r.infos()
            moved = {n: (p, infos[n]["pid"]) for n, p in before.items() if n != target and infos[n]["pid"] != p}
            assert not moved, f"killing {target} changed other programs' pids: {moved}"
            assert f"exited: {target} (terminated by SIGKILL; not expected)" in r.log("supervisord")
            assert all(infos[p]["statename"] == "RUNNING" for p in RUNNING), infos
            after_kill[target] = {d["capture_id"] for d in stored(probe, killed_ms)}
        last_kill_ms = killed_ms

        # every program's output reached the terminal, prefixed with its name
        terminal = r.terminal.read_text(errors="replace")
        for program in (*RUNNING, "supervisord"):
            assert re.search(rf"^{program}\s+\| ", terminal, re.M), f"no '{program} |' line in the terminal"

        # QoS 1 events only: the broker does not queue QoS 0 telemetry for the recorder while it is away
        # (deploy/mosquitto/test.conf, queue_qos0_messages false), so that telemetry is not stored by design
        seen = {
            m.json["id"]: m
            for m in list(probe.messages)
            if m.at >= window_from and not m.retained and registry.kind(m.json["type"]).qos > 0
        }
        # the recorder commits within batch_ms: the last of these events are in its store before the stop
        # when the recorder was back after its kill: a command is published with an MQTT message expiry
        # (registry expiry_s), so one that waited longer than that for the recorder is dropped by the broker
        # by design (its consumer would refuse it anyway)
        back_ms = min(
            time_ms_of(m.json["time"])
            for m in list(probe.messages)
            if m.topic == "fgc/rig1/recorder/status"
            and m.json["data"]["state"] == "online"
            and time_ms_of(m.json["time"]) > kills["recorder"]
        )
        try:
            wait_until(lambda: not set(seen) - recorded_ids(r), 60, "the recorder to store every event the probe saw")
        except AssertionError:
            pass  # the assertion below names what is missing, and when, against the kills
        stop_and_check(r, signal.SIGINT)  # Ctrl-C
    finally:
        probe.close()

    from recorder import query

    conn = query.connect(r.run_dir / "events.sqlite")
    recorded = [e.id for e in query.iter_events(conn)]
    assert len(recorded) == len(set(recorded)), "an event was stored twice"
    missing = set(seen) - set(recorded)

    def expired_while_the_recorder_was_away(m) -> bool:
        expiry_s = registry.kind(m.json["type"]).expiry_s
        at = time_ms_of(m.json["time"])
        return bool(expiry_s) and kills["recorder"] <= at and at + expiry_s * 1000 < back_ms

    expired = {i for i in missing if expired_while_the_recorder_was_away(seen[i])}
    missing -= expired
    assert not missing, (
        f"{len(missing)} of {len(seen)} events the probe saw are not in the recorder: "
        f"{sorted({(seen[i].topic, seen[i].json['type'], seen[i].json['time']) for i in missing})[:10]}; "
        f"kills at {kills}, the recorder back at {back_ms} ({len(expired)} commands expired while it was away)"
    )
    catalog = {c.capture_id: c for c in query.captures(conn)}
    with_files = [c for c in catalog.values() if c.files and c.trigger_ms is not None]
    assert any(c.trigger_ms < first_kill_ms for c in with_files), "the catalog has no capture from before the kills"
    assert any(c.trigger_ms > last_kill_ms for c in with_files), "the catalog has no capture from after the last kill"
    for target, ids in after_kill.items():
        assert any(catalog.get(cid) and catalog[cid].files for cid in ids), f"no capture after killing {target}"


@pytest.mark.timeout(300)
def test_sigterm_stops_services_then_simulators_then_the_broker(rig):
    r = rig(**FAST)
    probe = r.probe()
    try:
        r.wait_running(list(RUNNING))
        wait_for_captures(r, probe, 0, set(), "at start")
        # a config without [uplink]: the optional programs are in the roster but never started
        infos = r.infos()
        assert OPTIONAL and all(infos[p]["statename"] == "STOPPED" for p in OPTIONAL), infos
    finally:
        probe.close()
    stop_and_check(r, signal.SIGTERM)
