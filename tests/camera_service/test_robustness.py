"""Nothing lost, nothing stalls (issue 8, the camera-service's part), on a real broker with fake
cameras: every hostile input class on the trigger topic is an fgc.error and the next trigger is served
at once; retained and stale triggers are refused; a capture id survives a restart; the spool quota
refuses frames, says so in the camera status and clears by itself; a writable spool dir stops the start."""

from __future__ import annotations

import json
import os
import subprocess
import time

import pytest

from fgc_common.envelope import make_envelope

from .conftest import BINARY, RIG, camera_entry

pytestmark = pytest.mark.integration

TRIGGER_TOPIC = f"fgc/{RIG}/camera/cmd/trigger"


def envelope(data: dict, **over) -> dict:
    env = make_envelope(f"fgc/{RIG}/scheduler", "fgc.camera.trigger.v1", data, 1)
    env.update(over)
    return env


def good(capture_id: str = "x") -> dict:
    return {"capture_id": capture_id, "unix_ms": int(time.time() * 1000), "yaw_deg": 0.0, "pitch_deg": 0.0}


@pytest.mark.timeout(90)
def test_hostile_inputs_are_reported_and_the_next_trigger_is_served(camera_rig):
    rig = camera_rig(["Mono8"], width=64, height=48)
    p = rig.probe
    body = json.dumps(envelope(good()))
    old = time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime(time.time() - 3600))
    cases = [
        ("[" * 20000 + "]" * 20000, "input.too_deep"),
        (body.replace('"capture_id": "x"', '"capture_id": "x", "capture_id": "y"'), "input.duplicate_key"),
        (json.dumps(envelope(good(), time="2026-13-01T00:00:00.000Z")), "input.invalid_time"),
        (json.dumps(envelope(good(), time="0000-01-01T00:00:00.000Z")), "input.invalid_time"),
        (body.replace('"yaw_deg": 0.0', '"yaw_deg": ' + "9" * 30), "input.number_out_of_range"),
        (body.replace('"sequence": 1', '"sequence": 18446744073709551616'), "input.number_out_of_range"),
        (body.replace('"yaw_deg": 0.0', '"yaw_deg": Infinity'), "input.malformed_json"),
        (body[:-1] + " " * (65537 - len(body)) + "}", "input.too_large"),
        (
            json.dumps(envelope(good(), type="fgc.made_up.v1", dataschema="urn:fgc:schema:fgc.made_up.v1")),
            "input.unknown_type",
        ),
        (json.dumps(envelope(good("stale"), time=old)), "input.expired"),
    ]
    for payload, _ in cases:
        p.send_raw(TRIGGER_TOPIC, payload)
    errs = p.wait_type("fgc.error.v1", count=len(cases), timeout=20)
    assert [e.data["code"] for e in errs] == [c for _, c in cases]
    assert all(e.data["topic"] == TRIGGER_TOPIC for e in errs)
    # a payload of exactly the limit is accepted (a fresh trigger padded with whitespace)
    fresh = json.dumps(envelope(good("at-limit")))
    at_limit = fresh[:-1] + " " * (65536 - len(fresh)) + "}"
    assert len(at_limit.encode()) == 65536
    p.send_raw(TRIGGER_TOPIC, at_limit)
    rig.wait_frames("at-limit", 1)
    assert rig.stack.alive("camera_service")
    rig.trigger("after-hostile")
    rig.wait_frames("after-hostile", 1, timeout=5)
    assert rig.assert_all_valid() > len(cases)


@pytest.mark.timeout(60)
def test_retained_trigger_is_refused(camera_rig):
    rig = camera_rig(["Mono8"], width=64, height=48)
    rig.stack.stop("camera_service")
    rig.probe.send_raw(TRIGGER_TOPIC, json.dumps(envelope(good("retained-1"))), retain=True)
    restarted = time.monotonic()
    rig.start_service()  # subscribes and is handed the retained copy
    rig.wait_status("cam0", True, after=restarted, timeout=30)
    err = rig.probe.wait_for(lambda _: rig.errors(code="input.retained"), 10, "input.retained")
    assert err[0].data["topic"] == TRIGGER_TOPIC
    assert not rig.frames("retained-1")
    rig.probe.send_raw(TRIGGER_TOPIC, b"", retain=True)  # clear it


@pytest.mark.timeout(90)
def test_capture_id_taken_before_a_restart_is_refused(camera_rig):
    rig = camera_rig(["Mono8"], width=64, height=48)
    rig.trigger("once-1")
    (frame,) = rig.wait_frames("once-1", 1)
    before = os.stat(frame.data["spool_path"]).st_mtime_ns
    assert rig.stack.stop("camera_service") == 0
    restarted = time.monotonic()
    rig.start_service()
    rig.wait_status("cam0", True, after=restarted, timeout=30)
    rig.trigger("once-1")  # a replayed trigger
    err = rig.probe.wait_for(lambda _: rig.errors("once-1", "camera.duplicate_capture"), 10, "duplicate refused")
    assert "already taken" in err[0].data["message"]
    rig.trigger("once-2")
    rig.wait_frames("once-2", 1)
    assert len(rig.frames("once-1")) == 1
    assert os.stat(frame.data["spool_path"]).st_mtime_ns == before


@pytest.mark.timeout(90)
def test_spool_quota_refuses_reports_and_resumes_by_itself(fake_cameras, rig_config, stack, probe, schemas, tmp_path):
    from .conftest import CameraRig

    cams = fake_cameras(1, first=11)
    entry = camera_entry("cam0", cams[0].host, "Mono8", 64, 48)
    # one 64x48 Mono8 frame is 3072 pixel bytes plus a ~400-byte header: room for one, not two
    config = rig_config(camera_service={"cameras": [entry], "spool_max_bytes": 5000})
    rig = CameraRig(cams, config, tmp_path / "run" / "spool", probe, stack(config), [entry], schemas)
    rig.start_service()
    st = rig.wait_status("cam0", True, timeout=30)
    assert st["spool_full"] is False
    rig.trigger("q-1")
    (f1,) = rig.wait_frames("q-1", 1)
    rig.trigger("q-2")
    err = rig.probe.wait_for(lambda _: rig.errors("q-2", "spool.full"), 10, "spool.full")
    assert "q-2" in err[0].data["message"]
    full = rig.probe.wait_for(lambda _: (s := rig.status("cam0")) and s.get("spool_full") is True and s, 10, "full")
    assert full["online"] is True
    assert not (rig.spool / "q-2.cam0.frame").exists()
    os.unlink(f1.data["spool_path"])  # the encoder-worker took the frame
    rig.probe.wait_for(lambda _: rig.status("cam0").get("spool_full") is False, 10, "spool_full cleared")
    rig.trigger("q-3")
    rig.wait_frames("q-3", 1)
    retained = [m for m in rig.probe.on_topic(f"fgc/{RIG}/camera/cam0/status") if m.data.get("spool_full")]
    assert retained, "the spool_full status was published"
    rig.assert_all_valid()


@pytest.mark.timeout(30)
@pytest.mark.parametrize("mode", [0o777, 0o775])
def test_writable_spool_dir_stops_the_start_with_status_2(rig_config, tmp_path, mode):
    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built")
    spool = tmp_path / "open-spool"
    spool.mkdir()
    spool.chmod(mode)
    config = rig_config(
        camera_service={"spool_dir": str(spool), "cameras": [camera_entry("cam0", "127.0.0.1", "Mono8", 64, 48)]}
    )
    r = subprocess.run([str(BINARY), "--config", str(config)], capture_output=True, timeout=20)
    assert r.returncode == 2, r.stderr
    assert b"group- or world-writable" in r.stderr, r.stderr
