"""The pure read model, fed recorded event sequences (no broker, no browser, the clock passed in)."""

from __future__ import annotations

from dashboard.config import Grid
from dashboard.readmodel import RigState
from tests.dashboard.events import T0, Sequence

GRID = Grid(((-30.0, 0.0), (0.0, 0.0), (30.0, 0.0), (30.0, 20.0), (0.0, 20.0), (-30.0, 20.0)))
LABELS = ["cam0", "cam1", "cam2", "cam3"]


def fold(seq: Sequence, **kw) -> RigState:
    state = RigState("rig1", GRID, **kw)
    for topic, env, retained, at in seq.events:
        state.apply(topic, env, retained, at)
    return state


def rig_up(seq: Sequence) -> Sequence:
    for name in ("motor_gateway", "scheduler", "camera_service", "encoder_worker", "recorder"):
        seq.status(name, retained=True)
    for lb in LABELS:
        seq.camera(lb, True)
    seq.scheduler(index=0)
    return seq


def by_name(items: list[dict], key: str = "name") -> dict[str, dict]:
    return {i[key]: i for i in items}


def test_a_service_going_offline_shows_its_last_will_reason_and_when_it_was_last_heard():
    seq = rig_up(Sequence())
    seq.after(1000).telemetry(10.0)
    seq.after(4000).status("motor_gateway", "offline", "connection lost")
    state = fold(seq)
    snap = state.snapshot(seq.now + 3000)
    gw = by_name(snap["services"])["motor_gateway"]
    assert gw["online"] is False and gw["state"] == "offline" and gw["reason"] == "connection lost"
    assert gw["heard_s"] == 3.0  # the last will itself was heard 3 s before "now"
    assert by_name(snap["services"])["scheduler"]["online"] is True


def test_a_retained_status_counts_as_heard_at_its_own_time_not_at_arrival():
    seq = Sequence()
    env = seq.status("recorder", retained=True)
    state = RigState("rig1", GRID)
    state.apply("fgc/rig1/recorder/status", env, True, T0 + 60_000)  # delivered a minute after it was sent
    assert by_name(state.snapshot(T0 + 60_000)["services"])["recorder"]["heard_s"] == 60.0


def test_a_camera_lost_and_back_changes_state_counts_the_loss_and_restarts_its_since_time():
    seq = rig_up(Sequence())
    seq.after(2000).camera("cam2", False, reason="no answer from 127.0.0.3")
    mid = fold(seq).snapshot(seq.now + 500)
    cam2 = by_name(mid["cameras"], "label")["cam2"]
    assert cam2["online"] is False and cam2["reason"] == "no answer from 127.0.0.3"
    assert cam2["lost"] == 1 and cam2["since_s"] == 0.5
    seq.after(5000).camera("cam2", True, frames=3)
    snap = fold(seq).snapshot(seq.now + 1000)
    cam2 = by_name(snap["cameras"], "label")["cam2"]
    assert cam2["online"] is True and cam2["lost"] == 1 and cam2["since_s"] == 1.0
    assert cam2["serial"] == "FGC-SIM-2" and cam2["settings"]["PixelFormat"] == "Mono8"
    assert all(c["online"] for c in snap["cameras"])


def test_a_scheduler_error_shows_as_error_condition_with_its_reason_and_in_the_latest_errors():
    seq = rig_up(Sequence())
    seq.after(100).error("scheduler", "scheduler.motor_fault", "yaw axis reports a fault (flags 0x4)")
    seq.scheduler(phase="fault", index=2, last_error="scheduler.motor_fault: yaw axis reports a fault (flags 0x4)")
    snap = fold(seq).snapshot(seq.now)
    s = snap["scheduler"]
    assert s["condition"] == "error" and s["phase"] == "fault"
    assert s["last_error"].startswith("scheduler.motor_fault")
    assert s["next_waypoint"] == {"yaw_deg": 30.0, "pitch_deg": 0.0}  # grid index 2
    assert snap["errors"][0]["code"] == "scheduler.motor_fault" and snap["errors"][0]["source"] == "fgc/rig1/scheduler"


def test_paused_and_point_mode_are_told_apart():
    seq = rig_up(Sequence())
    seq.scheduler(code=1, active=False, hdg=135.0)
    s = fold(seq).snapshot(seq.now)["scheduler"]
    assert (s["mode"], s["condition"], s["next_waypoint"]) == ("point", "paused", {"heading": 135.0})


def test_a_capture_with_a_missing_camera_names_it_after_the_trigger_timeout():
    seq = rig_up(Sequence())
    seq.after(1000)
    t = seq.capture("cap-1", -30.0, 0.0, ["cam0", "cam1", "cam3"], grid_index=0)
    pending = fold(seq, pending_s=10).snapshot(seq.now)["captures"]["recent"][0]
    assert pending["status"] == "pending" and pending["missing"] == ["cam2"]
    seq.at(t + 5000).error("scheduler", "scheduler.trigger_timeout", "no frame from cam2", capture_id="cap-1")
    snap = fold(seq, pending_s=10).snapshot(seq.now)
    cap = snap["captures"]["recent"][0]
    assert cap["capture_id"] == "cap-1" and cap["expected"] == LABELS
    assert cap["stored"] == ["cam0", "cam1", "cam3"] and cap["missing"] == ["cam2"]
    assert cap["status"] == "incomplete" and cap["failed"] == {"*": "scheduler.trigger_timeout"}
    # the mosaic shows what did arrive at that waypoint
    cov = fold(seq).coverage_view(seq.now)
    cell = cov["rows"][1]["cells"][0]  # pitch 0 is the lower row, yaw -30 the first column
    assert (cell["yaw_deg"], cell["pitch_deg"], cell["grid_index"]) == (-30.0, 0.0, 0)
    assert sorted(cell["images"]) == ["cam0", "cam1", "cam3"]
    assert cell["images"]["cam0"]["capture_id"] == "cap-1" and cell["images"]["cam0"]["age_s"] == 5.0


def test_the_grid_and_the_pending_time_come_from_the_schedulers_state_not_its_config():
    seq = Sequence()
    for lb in LABELS:
        seq.camera(lb, True)
    seq.after(100).capture("early", 30.0, 20.0, ["cam0"], grid_index=3)  # before any state: no grid yet
    points = [[y, p] for y, p in GRID.points]
    seq.scheduler(index=0, grid=points, trigger_timeout_s=3.0, move_timeout_s=15.0)
    state = RigState("rig1")  # no grid given: the dashboard reads none from [scheduler]
    for topic, env, retained, at in seq.events:
        state.apply(topic, env, retained, at)
    assert state.grid == GRID and state.pending_ms == 5000  # the scheduler's 3 s, plus the margin
    cov = state.coverage_view(seq.now)
    top = {c["grid_index"]: c for c in cov["rows"][0]["cells"]}
    assert cov["waypoints"] == 6 and top[3]["images"]["cam0"]["capture_id"] == "early"  # placed again
    seq.scheduler(index=0, grid=[[0.0, 0.0]])  # restarted with another grid
    topic, env, retained, at = seq.events[-1]
    state.apply(topic, env, retained, at)
    assert state.coverage_view(seq.now)["waypoints"] == 1


def test_a_camera_that_was_offline_at_trigger_time_is_not_expected():
    seq = rig_up(Sequence())
    seq.camera("cam3", False)
    seq.after(100).capture("cap-2", 0.0, 0.0, ["cam0", "cam1", "cam2"], grid_index=1)
    cap = fold(seq).snapshot(seq.now)["captures"]["recent"][0]
    assert cap["expected"] == ["cam0", "cam1", "cam2"] and cap["status"] == "complete" and cap["missing"] == []


def test_a_camera_service_error_for_one_camera_marks_that_camera_failed():
    seq = rig_up(Sequence())
    seq.after(100).capture("cap-3", 0.0, 0.0, ["cam0", "cam1", "cam2"], grid_index=1)
    seq.error("camera_service", "camera.timeout", "cam3: no frame within 3000 ms", capture_id="cap-3")
    cap = fold(seq).snapshot(seq.now)["captures"]["recent"][0]
    assert cap["failed"] == {"cam3": "camera.timeout"} and cap["status"] == "incomplete"


def test_the_mosaic_keeps_the_newest_image_of_each_camera_per_waypoint_and_code_1_headings_apart():
    seq = rig_up(Sequence())
    seq.after(100).capture("old", 30.0, 20.0, LABELS, grid_index=3)
    seq.after(10_000).capture("new", 30.0, 20.0, ["cam0"], grid_index=3)
    seq.scheduler(code=1, hdg=135.0)
    seq.after(3000).capture("hdg", 135.0, 20.0, ["cam1"])  # code 1: no grid index
    state = fold(seq)
    cov = state.coverage_view(seq.now)
    top = {c["grid_index"]: c for c in cov["rows"][0]["cells"]}
    assert top[3]["images"]["cam0"]["capture_id"] == "new" and top[3]["images"]["cam1"]["capture_id"] == "old"
    assert cov["filled"] == 1 and cov["waypoints"] == 6
    assert cov["headings"][0]["heading"] == 135.0 and list(cov["headings"][0]["images"]) == ["cam1"]
    assert cov["heading_history"][0]["heading"] == 135.0 and cov["mode"] == "point"
    assert by_name(state.snapshot(seq.now)["cameras"], "label")["cam0"]["latest"]["capture_id"] == "new"


def test_seeded_history_from_the_store_places_images_by_grid_index_or_nearest_waypoint():
    past = Sequence()
    past.capture("seeded", 0.0, 20.0, ["cam0"], grid_index=4)
    past.stored("untriggered", "cam1", past.now, yaw=-29.8, pitch=0.2)  # no trigger recorded: nearest waypoint
    state = RigState("rig1", GRID)
    for _, env, _, _ in past.events:
        state.seed(env)
    cov = state.coverage_view(past.now)
    cells = {c["grid_index"]: c for row in cov["rows"] for c in row["cells"]}
    assert cells[4]["images"]["cam0"]["capture_id"] == "seeded"
    assert cells[0]["images"]["cam1"]["capture_id"] == "untriggered"
    assert state.snapshot(past.now)["services"] == []  # seeding is history, not liveness


def test_rates_history_gaps_and_results():
    seq = rig_up(Sequence())
    for i in range(6):
        seq.after(10_000).telemetry(float(i), 1.0)
        seq.capture(f"c{i}", float(i), 1.0, ["cam0"])
    seq.gap("fgc/rig1/motor_gateway", 10, 14)
    seq.result("ui-1", False, "target_hdg 200.0 outside the yaw limits [-150.0, 150.0] deg")
    snap = fold(seq, history_s=120).snapshot(seq.now)
    assert snap["captures"]["per_minute"] == 6 and snap["captures"]["stored_per_minute"] == 6
    h = snap["history"]
    assert h["yaw"] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0] and h["pitch"] == [1.0] * 6
    assert sum(h["rate"]) == 6 and len(h["rate"]) == 12
    assert snap["motor"]["yaw"]["degrees"] == 5.0
    assert snap["gaps"][0]["missing"] == 4
    assert snap["results"][0]["accepted"] is False and "yaw limits" in snap["results"][0]["reason"]
    later = fold(seq, history_s=120).snapshot(seq.now + 61_000)["captures"]
    assert later["per_minute"] == 0


def test_the_tail_filters_by_type_prefix_topic_filter_and_source():
    seq = rig_up(Sequence())
    seq.after(10).telemetry(1.0)
    seq.capture("t1", 0.0, 0.0, ["cam0", "cam1"])
    tail = fold(seq).tail
    assert [e.type for e in tail.query(type_="fgc.image")] == ["fgc.image.stored.v1"] * 2
    assert [e.topic for e in tail.query(topic="fgc/rig1/camera/+/frame")] == [
        "fgc/rig1/camera/cam0/frame",
        "fgc/rig1/camera/cam1/frame",
    ]
    assert {e.source for e in tail.query(source="encoder")} == {"fgc/rig1/encoder_worker"}
    last = tail.last_seq
    assert tail.query(after=last) == [] and tail.query(after=last - 1)[0].seq == last
    assert len(tail.query(limit=3)) == 3
