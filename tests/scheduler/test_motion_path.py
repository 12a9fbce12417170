"""scheduler <-> motor-gateway <-> motor-sim (real pty) on a real Mosquitto, checked against the sim's truth.

The simulator's trace holds the TRUE position per physics step; every trigger must fall where both
axes truly stood still within tolerance of the waypoint (counts -> degrees with the gateway's
calibration), not merely where the scheduler believed they did.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fgc_common.config import load_config
from fgc_common.schemas import store
from motor_gateway.config import MotorGatewaySettings
from scheduler.config import SchedulerSettings
from scheduler.control import wrap180
from scheduler.grid import Grid

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

SRC = "fgc/rig1/scheduler"
TOL = 0.05
SETTLE_MS = 150
TELEMETRY_LAG_MS = 50  # the scheduler sees the truth this late at most (20 ms ST period + transport)
SCHED = {
    "interval_s": 0.1,
    "settle_ms": SETTLE_MS,
    "settle_tolerance_deg": TOL,
    "move_timeout_s": 10.0,
    "trigger_timeout_s": 5.0,
    "restore_wait_s": 1.0,
    "grid": {"yaw_deg": {"start": 0.0, "stop": 8.0, "step": 2.0}, "pitch_deg": [0.0, 1.5]},
}


def rig(rig_config, tmp_path: Path, **sched):
    trace = tmp_path / "run" / "trace.jsonl"
    cfg = rig_config(scheduler={**SCHED, **sched}, motor_sim={"trace_path": str(trace), "telemetry_hz": 50.0})
    return cfg, trace


def start_all(stack, cfg, probe):
    s = stack(cfg)
    s.start("motor_sim")
    s.start("motor_gateway")
    probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data["kind"] == "link_up", timeout=15)
    s.start("scheduler")
    return s


def triggers(probe) -> list[dict]:
    return [m.data for m in probe.of_type("fgc.camera.trigger.v1")]


def read_trace(path: Path) -> list[dict]:
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass  # the last line may be cut while the sim writes it
    return out


class Truth:
    """The simulator's trace in degrees, via the gateway's calibration."""

    def __init__(self, cfg_path: Path, trace_path: Path):
        gw = load_config("motor_gateway", MotorGatewaySettings, cfg_path).service
        self.yaw, self.pitch = gw.yaw.axis("yaw"), gw.pitch.axis("pitch")
        self.records = read_trace(trace_path)

    def window(self, t0_ms: int, t1_ms: int) -> list[dict]:
        return [r for r in self.records if t0_ms <= r["unix_ms"] <= t1_ms]

    def assert_still_at(self, trigger: dict, yaw_deg: float, pitch_deg: float) -> None:
        """Over the part of the settle window the telemetry lag surely covers: still and in tolerance."""
        t = trigger["unix_ms"]
        recs = self.window(t - (SETTLE_MS - TELEMETRY_LAG_MS), t)
        assert len(recs) >= 10, f"trace has no records around trigger at {t}"
        for r in recs:
            y = self.yaw.raw_degrees(r["yaw_counts"])
            p = self.pitch.raw_degrees(r["pitch_counts"])
            assert r["yaw_velocity"] == 0 and r["pitch_velocity"] == 0, f"axis moving at {r} (trigger {trigger})"
            assert abs(wrap180(y - yaw_deg)) <= TOL and abs(p - pitch_deg) <= TOL, (
                f"true position yaw {y} pitch {p} not within {TOL} of ({yaw_deg}, {pitch_deg}) at {r['unix_ms']}"
            )
        # what the trigger reports agrees with the truth
        last = recs[-1]
        assert abs(wrap180(trigger["yaw_deg"] - self.yaw.raw_degrees(last["yaw_counts"]))) <= TOL
        assert abs(trigger["pitch_deg"] - self.pitch.raw_degrees(last["pitch_counts"])) <= TOL


def expected_walk(n_points: int, steps: int, index: int = 0, direction: int = 1) -> list[int]:
    grid = Grid(list(range(n_points)), [0.0])
    seq = [index]
    while len(seq) < steps:
        index, direction = grid.advance(index, direction)
        seq.append(index)
    return seq


def assert_scheduler_messages_valid(probe) -> None:
    for m in probe.messages:
        try:
            env = m.json
        except ValueError:
            continue
        if isinstance(env, dict) and env.get("source") == SRC:
            store().validate_event(env)


def test_twenty_waypoints_trigger_only_when_truly_settled_and_a_restart_resumes(rig_config, tmp_path, stack, probe):
    cfg, trace = rig(rig_config, tmp_path)
    grid = load_config("scheduler", SchedulerSettings, cfg).service.build_grid()
    s = start_all(stack, cfg, probe)
    probe.wait_type("fgc.camera.trigger.v1", count=20, timeout=60)

    # restart mid-scan: it must resume at the retained grid index
    s.stop("scheduler")
    before = len(triggers(probe))
    retained = [m for m in probe.of_type("fgc.scheduler.state.v1") if m.json["source"] == SRC][-1].data
    s.start("scheduler")
    probe.wait_type("fgc.camera.trigger.v1", count=before + 4, timeout=30)
    s.stop("scheduler")

    truth = Truth(cfg, trace)
    trigs = triggers(probe)
    first_run, second_run = trigs[:before], trigs[before:]
    assert [t["grid_index"] for t in first_run] == expected_walk(len(grid), before)
    assert second_run[0]["grid_index"] == retained["grid_index"]
    assert [t["grid_index"] for t in second_run] == expected_walk(
        len(grid), len(second_run), retained["grid_index"], retained["grid_direction"]
    )
    for t in trigs:
        wp = grid[t["grid_index"]]
        truth.assert_still_at(t, wp.yaw_deg, wp.pitch_deg)
    codes = [m.data["code"] for m in probe.of_type("fgc.error.v1")]
    assert codes == [], f"unexpected errors: {codes}"
    assert "resumed from retained state" in s.log("scheduler")
    assert "Traceback" not in s.log("scheduler") + s.log("motor_gateway")
    assert_scheduler_messages_valid(probe)


def test_control_code_1_points_at_a_heading_with_pitch_held(rig_config, tmp_path, stack, probe):
    cfg, trace = rig(rig_config, tmp_path, grid={"yaw_deg": [0.0, 2.0], "pitch_deg": [1.5]})
    s = start_all(stack, cfg, probe)
    probe.wait_type("fgc.camera.trigger.v1", count=2, timeout=30)
    req = probe.send("fgc/rig1/control/set", "fgc.control.set.v1", {"control_code": 1, "target_hdg": 355.0})
    res = probe.wait_type("fgc.control.result.v1")[0].data
    assert res["accepted"] and res["correlation_id"] == req["id"]
    heading = probe.wait_type("fgc.camera.trigger.v1", where=lambda m: "grid_index" not in m.data, count=2, timeout=20)
    s.stop("scheduler")
    truth = Truth(cfg, trace)
    for t in heading:
        truth.assert_still_at(t.data, -5.0, 1.5)  # heading 355 = yaw -5 inside [-180, 180]; pitch held
    moves = [m.data for m in probe.of_type("fgc.motor.cmd.v1") if m.data["action"] == "move"]
    assert any(m["yaw_deg"] == -5.0 and m["pitch_deg"] == 1.5 for m in moves)
    assert [m.data["code"] for m in probe.of_type("fgc.error.v1")] == []
    assert_scheduler_messages_valid(probe)
