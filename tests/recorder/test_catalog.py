"""Capture catalog projection (pure core): trigger + frames + stored files -> one capture per id."""

from recorder.catalog import FRAME, STORED, TRIGGER, project

from .helpers import frame, stored, trigger


def test_a_full_capture_joins_trigger_frames_and_files():
    cat = project(
        [
            (TRIGGER, "e1", trigger("cap1", unix_ms=1000, yaw=30.0, pitch=-5.0)),
            (FRAME, "e2", frame("cap1", "cam0")),
            (FRAME, "e3", frame("cap1", "cam1")),
            (STORED, "e4", stored("cap1", "cam1", size=10)),
            (STORED, "e5", stored("cap1", "cam0", size=20)),
        ]
    )
    cap = cat["cap1"]
    assert (cap.trigger_ms, cap.yaw_deg, cap.pitch_deg, cap.grid_index) == (1000, 30.0, -5.0, 3)
    assert cap.cameras == ["cam0", "cam1"] and cap.complete and cap.total_bytes == 30
    d = cap.to_dict()
    assert [f["label"] for f in d["files"]] == ["cam0", "cam1"]
    assert d["files"][0]["path"] == "data/cam0/1700000000000.jxl" and d["trigger_event_id"] == "e1"


def test_missing_file_makes_it_incomplete_and_captures_stay_separate():
    cat = project(
        [
            (TRIGGER, "a", trigger("c1")),
            (FRAME, "b", frame("c1", "cam0")),
            (TRIGGER, "c", trigger("c2")),
            (FRAME, "d", frame("c2", "cam0")),
            (STORED, "e", stored("c2", "cam0")),
        ]
    )
    assert list(cat) == ["c1", "c2"]
    assert not cat["c1"].complete and cat["c2"].complete


def test_first_trigger_wins_and_a_reencode_replaces_the_file():
    cat = project(
        [
            (TRIGGER, "t1", trigger("c", yaw=1.0)),
            (TRIGGER, "t2", trigger("c", yaw=2.0)),
            (FRAME, "f", frame("c", "cam0")),
            (STORED, "s1", stored("c", "cam0", size=5)),
            (STORED, "s2", stored("c", "cam0", size=5)),
        ]
    )
    cap = cat["c"]
    assert cap.yaw_deg == 1.0 and cap.trigger_event_id == "t1"
    assert len(cap.files) == 1 and cap.files["cam0"].event_id == "s2"


def test_without_a_trigger_the_stored_event_gives_the_position():
    cap = project([(STORED, "s", stored("orphan", "cam2"))])["orphan"]
    assert cap.trigger_ms is None and cap.yaw_deg == 10.0 and not cap.complete


def test_other_types_and_events_without_capture_id_are_ignored():
    assert project([("fgc.motor.cmd.v1", "x", {"capture_id": "nope"}), (FRAME, "y", {"label": "cam0"})]) == {}
