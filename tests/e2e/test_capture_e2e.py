"""The whole rig in simulation: trigger to .jxl decoded back and compared, with the encoder-worker killed.

broker, motor_sim (pty), motor_gateway, scheduler, 4 Aravis fake GigE Vision cameras, camera_service (C++),
encoder_worker and recorder all run as real processes. K >= 10 captures must give 4K .jxl files. Each
one is decoded with djxl and compared pixel-exact (lossless) with what the fake camera sent for that
frame id. For Mono8/Mono16 that is the fake camera's formula. For RGB8 it is its colour table, learnt
from a capture by an independent gi/Aravis client (tests/camera_service/pattern.py, checked there
against that client). Each CamEvent's yaw/pitch must equal the trigger's encoder position. The
encoder-worker is SIGKILLed mid-run and restarted, and no capture may go missing: every camera of
every trigger ends as a stored image or as an fgc.error the camera-service published for it (the fake
camera's stream occasionally goes silent; the service reports each lost frame and reopens the camera),
and at least K captures are whole. The recorder must hold every published event exactly once.
"""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
import pytest

from fgc_common.schemas import store
from tests.camera_service import pattern
from tests.camera_service.conftest import BINARY, camera_entry, reference_tables, schemas  # noqa: F401 (fixtures)
from tests.encoder_worker.helpers import DJXL, djxl_decode
from tests.harness.wait import wait_until

pytestmark = [pytest.mark.integration]

K = 12
FORMATS = ("Mono8", "Mono8", "Mono16", "RGB8")
W, H = 320, 240
FIRST_ADDR = 51  # 127.0.0.51..54: apart from the camera-service tests' addresses


def expected_frame(fmt: str, frame_id: int, tables) -> np.ndarray:
    raw = pattern.expected(fmt, frame_id, W, H, tables.get(fmt))
    if fmt == "Mono8":
        return raw.reshape(H, W)
    if fmt == "Mono16":
        return np.ascontiguousarray(raw).view("<u2").reshape(H, W).astype(np.uint16)
    return raw.reshape(H, W, 3)


def triggers(probe) -> dict[str, dict]:
    return {m.data["capture_id"]: m.data for m in probe.of_type("fgc.camera.trigger.v1")}


def stored_by_capture(probe) -> dict[str, dict[str, dict]]:
    out: dict[str, dict[str, dict]] = collections.defaultdict(dict)
    for m in probe.of_type("fgc.image.stored.v1"):
        out[m.data["capture_id"]][m.data["label"]] = m.data
    return out


def complete_captures(probe, labels) -> set[str]:
    return {cid for cid, by_label in stored_by_capture(probe).items() if set(by_label) == set(labels)}


def camera_failures(probe) -> set[tuple[str, str]]:
    """(capture id, label) of every frame the camera-service reported it could not deliver."""
    out = set()
    for m in probe.of_type("fgc.error.v1"):
        d = m.data
        if d["service"] == "camera_service" and d.get("capture_id") and d["code"].startswith("camera."):
            out.add((d["capture_id"], d["message"].split(":", 1)[0]))
    return out


@pytest.mark.timeout(300)
def test_k_captures_become_4k_decodable_jxl_files_through_an_encoder_crash(
    fake_cameras, reference_tables, rig_config, stack, probe, broker, tmp_path
):
    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built (cmake --build build/camera_service)")
    if not Path(DJXL).exists():
        pytest.skip("djxl (libjxl-tools) not installed")
    cams = fake_cameras(4, first=FIRST_ADDR)
    entries = [camera_entry(f"cam{i}", c.host, fmt, W, H) for i, (c, fmt) in enumerate(zip(cams, FORMATS))]
    cfg = rig_config(
        camera_service={"cameras": entries},
        scheduler={
            "interval_s": 0.2,
            "settle_ms": 100,
            "restore_wait_s": 0.5,
            "trigger_timeout_s": 10.0,
            "grid": {"yaw_deg": [-20.0, 0.0, 20.0], "pitch_deg": [0.0, 10.0]},
        },
        encoder_worker={
            "instance": "e2e",
            "effort": 1,
            "publish_timeout_s": 5.0,
            "rescan_s": 1.0,
            "orphan_age_s": 1.0,
            "retry_initial_s": 0.5,
            "retry_max_s": 2.0,
        },
    )
    s = stack(cfg)
    s.start("recorder")
    # its status follows its subscription on the same connection: from here on it misses nothing
    probe.wait_type(
        "fgc.service.status.v1",
        timeout=20,
        where=lambda m: m.topic == "fgc/rig1/recorder/status" and m.data["state"] == "online",
    )
    for name in ("encoder_worker", "camera_service", "motor_sim", "motor_gateway"):
        s.start(name)
    for e in entries:
        probe.wait_for(
            lambda _: any(m.data.get("online") for m in probe.on_topic(f"fgc/rig1/camera/{e['label']}/status")),
            timeout=30,
            what=f"{e['label']} online",
        )
    s.start("scheduler")

    # let a few captures through, then kill the encoder-worker with frames arriving
    probe.wait_for(
        lambda _: sum(len(v) for v in stored_by_capture(probe).values()) >= 8,
        timeout=60,
        what="the first stored images",
    )
    s.kill("encoder_worker")
    killed_at = len(triggers(probe))
    probe.wait_for(
        lambda _: len(triggers(probe)) >= killed_at + 2, timeout=60, what="captures while the encoder-worker is dead"
    )
    s.start("encoder_worker")
    labels = [e["label"] for e in entries]
    probe.wait_for(
        lambda _: len(complete_captures(probe, labels)) >= K, timeout=150, what=f"{K} captures with four stored images"
    )
    s.stop("scheduler")  # no new captures; everything triggered so far must be accounted for
    trig = triggers(probe)

    def accounted(_msgs):
        st, failed = stored_by_capture(probe), camera_failures(probe)
        return all(lb in st.get(cid, {}) or (cid, lb) in failed for cid in trig for lb in labels)

    try:
        probe.wait_for(accounted, timeout=60, what=f"every camera of {len(trig)} captures stored or reported")
    except AssertionError as exc:
        st, failed = stored_by_capture(probe), camera_failures(probe)
        missing = {cid: [lb for lb in labels if lb not in st.get(cid, {}) and (cid, lb) not in failed] for cid in trig}
        frames = collections.Counter(m.data["capture_id"] for m in probe.of_type("fgc.camera.frame.v1"))
        raise AssertionError(
            f"silently missing images {missing}; frame events per capture {dict(frames)}; "
            f"errors {[m.data for m in probe.of_type('fgc.error.v1')][:5]}"
        ) from exc
    # a frame the camera-service reported as failed (a fake camera's stream can go silent; the service
    # then reopens it) is an announced loss, never a silent one; at least K captures are whole
    failures = camera_failures(probe)
    assert all(cid in trig for cid, _ in failures)
    assert len(complete_captures(probe, labels)) >= K

    st = stored_by_capture(probe)
    paths = collections.defaultdict(set)
    for m in probe.of_type("fgc.image.stored.v1"):
        store().validate_event(m.json)
        paths[(m.data["capture_id"], m.data["label"])].add(m.data["path"])
    assert all(len(p) == 1 for p in paths.values()), "a capture was stored into two files"
    files = sorted((tmp_path / "data").glob("*/*.jxl"))
    assert len(files) == sum(len(v) for v in st.values()) and len(files) >= 4 * K

    fmt_of = {e["label"]: e["pixel_format"] for e in entries}
    for cid, t in trig.items():
        for label, ev in st.get(cid, {}).items():
            # the CamEvent carries the encoder position the scheduler triggered at
            assert (ev["yaw_deg"], ev["pitch_deg"], ev["unix_ms"]) == (t["yaw_deg"], t["pitch_deg"], t["unix_ms"])
            assert (ev["width"], ev["height"]) == (H, W) and ev["lossless"] is True
            got = djxl_decode(Path(ev["path"]), tmp_path)
            want = np.rot90(expected_frame(fmt_of[label], ev["frame_id"], reference_tables), 1)
            assert got.dtype == want.dtype and np.array_equal(got, want), (
                f"{cid}/{label} ({fmt_of[label]}, frame {ev['frame_id']}) differs from the fake camera's frame"
            )
    assert not list((tmp_path / "run" / "spool").glob("*.frame")), "frames left in the spool"
    assert s.log("encoder_worker").count("==== start #") == 2
    assert s.alive("recorder") and s.alive("camera_service")
    # every service, the C++ one too, logged in as its own broker user: none anonymous, none refused
    broker.assert_logged_in("recorder", "encoder_worker_e2e", "camera_service", "motor_gateway", "scheduler")

    # the recorder holds every event that was published, exactly once, and its catalog (a projection
    # of those events) lists every capture with its four files
    for name in ("camera_service", "encoder_worker", "motor_gateway", "motor_sim"):
        s.stop(name)
    from recorder import query

    db = tmp_path / "run" / "events.sqlite"
    published = {m.json["id"] for m in list(probe.messages)}  # the last offline statuses included

    def recorded_ids() -> set[str]:
        conn = query.connect(db)
        try:
            return {e.id for e in query.iter_events(conn)}
        finally:
            conn.close()

    wait_until(lambda: published <= recorded_ids(), 20, "the recorder to commit everything published", interval=0.2)
    s.stop("recorder")
    conn = query.connect(db)
    recorded = [e.id for e in query.iter_events(conn)]
    assert len(recorded) == len(set(recorded)), "an event was stored twice"
    missing = published - set(recorded)
    assert not missing, (
        f"{len(missing)} of {len(published)} published events are not in the recorder: "
        f"{[(m.topic, m.json['type'], m.json['sequence']) for m in probe.messages if m.json['id'] in missing]}"
    )
    catalog = {c.capture_id: c for c in query.captures(conn)}
    for cid in trig:
        assert sorted(catalog[cid].files) == sorted(st.get(cid, {})), cid
    for cid in complete_captures(probe, labels):
        assert catalog[cid].complete and sorted(catalog[cid].files) == ["cam0", "cam1", "cam2", "cam3"], cid
        assert {f.path for f in catalog[cid].files.values()} == {st[cid][lb]["path"] for lb in st[cid]}
