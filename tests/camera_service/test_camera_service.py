"""Integration tests of the camera-service: the built binary, a real Mosquitto, Aravis fake cameras
over GigE Vision on loopback. Each test says messages in -> files and events out."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from tests.harness.wait import wait_until

from . import pattern
from .conftest import RIG, read_spool

try:  # the encoder-worker's spool reader, when that service is present in this checkout
    from encoder_worker import spool as encoder_spool
except ImportError:  # pragma: no cover
    encoder_spool = None

pytestmark = pytest.mark.integration

TRIGGER_TOPIC = f"fgc/{RIG}/camera/cmd/trigger"


def check_spool_frame(event_data: dict, entry: dict, tables: dict) -> None:
    """The spool file of a frame event: complete, configured geometry/format, the fake camera's pixels."""
    path = Path(event_data["spool_path"])
    assert path.is_absolute() and path.name == f"{event_data['capture_id']}.{entry['label']}.frame"
    header, pixels = read_spool(path)
    assert {k: v for k, v in event_data.items() if k != "spool_path"} == header
    assert (header["width"], header["height"], header["pixel_format"]) == (
        entry["width"],
        entry["height"],
        entry["pixel_format"],
    )
    fmt = header["pixel_format"]
    assert header["payload_bytes"] == entry["width"] * entry["height"] * pattern.BPP[fmt]
    # the spool holds the frame rotated 90 deg CCW (the stored orientation): width rows of height pixels
    assert header["orientation"] == "rot90ccw"
    got = pattern.as_array(pixels, fmt, header["height"], header["width"])
    want = np.rot90(pattern.expected(fmt, header["frame_id"], header["width"], header["height"], tables[fmt]), 1)
    bad = np.argwhere((got != want).any(axis=2))
    assert bad.size == 0, f"{path}: {len(bad)} pixels differ from the fake camera's pattern, first at (y, x) {bad[0]}"
    if encoder_spool is not None:  # the consumer's own reader accepts the file (cross-service contract)
        frame = encoder_spool.parse(path.read_bytes(), path.name)
        assert frame.capture_id == event_data["capture_id"] and frame.pixels == pixels


@pytest.mark.timeout(120)
def test_50_triggers_give_200_whole_frames(camera_rig, reference_tables):
    formats = ["Mono8", "Mono16", "BayerRG8", "RGB8"]
    rig = camera_rig(formats, width=640, height=480)
    latencies = []
    for i in range(50):
        cid = f"cap-{i:03d}"
        t0 = time.monotonic()
        rig.trigger(cid, yaw=i * 1.5, pitch=-i * 0.25)
        frames = rig.wait_frames(cid, 4, timeout=10)
        latencies.append(max(f.at for f in frames) - t0)
    frames = rig.frames()
    assert len(frames) == 200
    assert not rig.errors(), [e.data for e in rig.errors()]
    by_label = {e["label"]: e for e in rig.entries}
    seen = set()
    for f in frames:
        d = f.data
        seen.add((d["capture_id"], d["label"]))
        i = int(d["capture_id"].split("-")[1])
        assert d["yaw_deg"] == i * 1.5 and d["pitch_deg"] == -i * 0.25
        assert d["serial"].startswith("FGC-SIM-")
        check_spool_frame(d, by_label[d["label"]], reference_tables)
    assert len(seen) == 200
    assert not list(rig.spool.glob(".*.tmp")), "temporary spool files left behind"
    assert rig.assert_all_valid() >= 200 + 5
    print(
        f"\ntrigger -> 4th frame event: p50 {np.percentile(latencies, 50) * 1000:.0f} ms, "
        f"max {max(latencies) * 1000:.0f} ms"
    )


@pytest.mark.timeout(120)
def test_killed_camera_goes_offline_others_keep_capturing_and_it_comes_back(camera_rig, reference_tables):
    rig = camera_rig(["Mono8", "Mono16", "Mono8", "RGB8"], width=320, height=240)
    for i in range(3):
        rig.trigger(f"pre-{i}")
        rig.wait_frames(f"pre-{i}", 4)
    killed_at = time.monotonic()
    rig.cams[1].kill()
    # keep triggering like the scheduler would; cam1 must go offline, the rest keep delivering
    n = itertools.count()
    wait_until(
        lambda: rig.trigger(f"during-{next(n)}") and not rig.status("cam1")["online"],
        20,
        "cam1 offline while triggers keep coming",
        interval=0.3,
    )
    off = rig.wait_status("cam1", False, after=killed_at, timeout=1)
    assert off["reason"]
    for i in range(5):
        rig.trigger(f"off-{i}")
        frames = rig.wait_frames(f"off-{i}", 3)
        assert sorted(f.data["label"] for f in frames) == ["cam0", "cam2", "cam3"]
    # the service itself says cam1 is offline: it was never handed off-4, so no frame can follow
    rig.trigger("probe-cam1", labels=["cam1"])
    rig.probe.wait_for(lambda _: rig.errors("probe-cam1", "camera.offline"), 5, "camera.offline for cam1")
    assert not rig.frames(label="cam1", capture_id="off-4")

    restarted_at = time.monotonic()
    rig.cams[1].start()  # a fresh fake camera: default 512x512 Mono8 until the service re-applies settings
    on = rig.wait_status("cam1", True, after=restarted_at, timeout=30)
    assert on["stats"]["reconnects"] >= 1
    assert on["settings"]["pixel_format"] == "Mono16" and on["settings"]["width"] == 320
    rig.trigger("back-0")
    frames = rig.wait_frames("back-0", 4)
    cam1 = [f for f in frames if f.data["label"] == "cam1"][0]
    check_spool_frame(cam1.data, rig.entries[1], reference_tables)
    rig.assert_all_valid()
    print(f"\ncam1 offline {off and 'detected'}; back online {time.monotonic() - restarted_at:.1f} s after restart")


@pytest.mark.timeout(150)
def test_packet_loss_frames_are_whole_or_reported(camera_rig, reference_tables):
    # The fake camera does not advertise packet resend (Aravis logs "Packet resend = no" for it), so a
    # frame that lost a packet cannot be repaired: it must be reported, never spooled. Small frames
    # (14 and 28 packets of 1400 bytes) make both outcomes likely at 2% loss.
    rig = camera_rig(["Mono8", "Mono16"], width=160, height=120, loss_per_thousand=20, frame_timeout_ms=1000)
    ids = [f"loss-{i:02d}" for i in range(30)]
    for cid in ids:
        rig.trigger(cid)
        rig.probe.wait_for(lambda _: len(rig.frames(cid)) + len(rig.errors(cid)) >= 2, 10, f"outcome of {cid}")
    whole = failed = 0
    for cid in ids:
        for e in rig.entries:
            f = rig.frames(cid, e["label"])
            errs = [x for x in rig.errors(cid) if x.data["message"].startswith(e["label"] + ":")]
            spool = rig.spool / f"{cid}.{e['label']}.frame"
            assert len(f) + len(errs) == 1, (cid, e["label"], [x.data for x in errs])
            if f:
                whole += 1
                check_spool_frame(f[0].data, e, reference_tables)
            else:
                failed += 1
                assert errs[0].data["code"] in ("camera.frame_incomplete", "camera.timeout")
                assert not spool.exists(), f"{spool} written for a failed frame"
    assert not list(rig.spool.glob(".*.tmp"))
    # the retained status (refreshed at most every 2 s) catches up with the frames reported failed
    rig.probe.wait_for(
        lambda _: (
            sum(
                rig.status(e["label"])["stats"]["incomplete"] + rig.status(e["label"])["stats"]["timeouts"]
                for e in rig.entries
            )
            >= failed
        ),
        10,
        "the status counters to include every failed frame",
    )
    stats = [rig.status(e["label"])["stats"] for e in rig.entries]
    incomplete = sum(s["incomplete"] + s["timeouts"] for s in stats)
    missing = sum(s["missing_packets"] for s in stats)
    resent = sum(s["resent_packets"] for s in stats)
    rig.assert_all_valid()
    print(f"\n2% GVSP loss: {whole} whole, {failed} reported; stream stats: missing {missing}, resent {resent}")
    assert whole > 0 and failed > 0
    assert incomplete == failed
    assert missing > 0


@pytest.mark.timeout(60)
def test_invalid_input_is_an_error_event_and_the_service_keeps_serving(camera_rig):
    rig = camera_rig(["Mono8"], width=64, height=48)
    p = rig.probe
    good = {"capture_id": "x", "unix_ms": 1, "yaw_deg": 0.0, "pitch_deg": 0.0}
    env = lambda data, type_="fgc.camera.trigger.v1": {  # noqa: E731
        "specversion": "1.0",
        "id": "0190a000-0000-7000-8000-000000000001",
        "source": "fgc/rig1/test_probe",
        "type": type_,
        "time": "2026-12-13T02:45:40.123Z",
        "datacontenttype": "application/json",
        "dataschema": f"urn:fgc:schema:{type_}",
        "sequence": 1,
        "data": data,
    }
    cases = [
        (b"{not json", "input.malformed_json"),
        (json.dumps(env(good)).replace('"yaw_deg": 0.0', '"yaw_deg": NaN').encode(), "input.malformed_json"),
        (json.dumps(env({**good, "capture_id": "../etc/passwd"})).encode(), "input.invalid_data"),
        (json.dumps(env({"capture_id": "y", "unix_ms": 1})).encode(), "input.invalid_data"),
        (json.dumps({**env(good), "time": "yesterday"}).encode(), "input.invalid_envelope"),
        (json.dumps(env(good, "fgc.motor.cmd.v1")).encode(), "input.unexpected_type"),
        (json.dumps(env({**good, "pad": "x" * 70000})).encode(), "input.too_large"),
        ("\u00e9\xff".encode("latin-1") + b"\x00", "input.not_utf8"),  # as in every Python consumer
    ]
    for payload, _ in cases:
        p.send_raw(TRIGGER_TOPIC, payload)
    errs = p.wait_type("fgc.error.v1", count=len(cases), timeout=10)
    assert [e.data["code"] for e in errs] == [c for _, c in cases]
    for e, (payload, _) in zip(errs, cases):
        assert e.data["service"] == "camera_service"
        assert e.data["topic"] == TRIGGER_TOPIC
        assert e.data["input_bytes"] == len(payload)
        assert len(e.data["input"]) <= 1024
    assert rig.stack.alive("camera_service")
    rig.trigger("after-garbage")
    rig.wait_frames("after-garbage", 1)
    assert rig.assert_all_valid() > len(cases)


@pytest.mark.timeout(60)
def test_duplicate_capture_id_is_ignored(camera_rig):
    rig = camera_rig(["Mono8", "Mono8"], width=64, height=48)
    rig.trigger("dup-1")
    first = rig.wait_frames("dup-1", 2)
    mtimes = {f.data["label"]: os.stat(f.data["spool_path"]).st_mtime_ns for f in first}
    rig.trigger("dup-1")
    rig.trigger("other-1")
    # each camera takes its captures in order and announces them in order on its own topic: a frame
    # for the repeated dup-1 would come before that camera's other-1 frame
    rig.wait_frames("other-1", 2)
    assert len(rig.frames("dup-1")) == 2
    assert {f.data["label"]: os.stat(f.data["spool_path"]).st_mtime_ns for f in first} == mtimes
    # named labels: only that camera
    rig.trigger("only-1", labels=["cam1"])
    only = rig.wait_frames("only-1", 1)
    rig.trigger("after-only")  # both cameras, after only-1: once both answered, cam0 had its chance
    rig.wait_frames("after-only", 2)
    assert [f.data["label"] for f in rig.frames("only-1")] == ["cam1"] == [only[0].data["label"]]
    rig.assert_all_valid()


@pytest.mark.timeout(60)
def test_status_retained_and_last_will(camera_rig, probe):
    rig = camera_rig(["Mono8"], width=64, height=48)
    svc = rig.probe.wait_for(
        lambda _: [m for m in rig.probe.on_topic(f"fgc/{RIG}/camera_service/status") if m.data["state"] == "online"],
        5,
        "service online",
    )[-1]
    assert svc.json["sequence"] >= 1 and svc.data["version"]
    st = rig.status("cam0")
    assert st["model"] == "Fake" and st["vendor"] == "Aravis" and st["serial"] == "FGC-SIM-0"
    assert st["address"] == rig.cams[0].host
    assert "gain_db (no Gain feature in dB" in " ".join(st["settings"]["unsupported"])
    killed = time.monotonic()
    rig.stack.kill("camera_service")  # SIGKILL: the broker publishes the will
    will = rig.probe.wait_for(
        lambda _: [
            m
            for m in rig.probe.on_topic(f"fgc/{RIG}/camera_service/status")
            if m.at >= killed and m.data["state"] == "offline"
        ],
        rig.entries and 60,
        "last will",
    )[-1]
    assert will.json["sequence"] == 0 and will.data["reason"] == "last will"
    rig.schemas.validate(will.json)
    # restart, then a clean stop: offline with reason, and every camera offline
    restarted = time.monotonic()
    rig.start_service()
    rig.wait_status("cam0", True, after=restarted, timeout=30)
    stopped = time.monotonic()
    assert rig.stack.stop("camera_service") == 0
    off = rig.probe.wait_for(
        lambda _: [
            m
            for m in rig.probe.on_topic(f"fgc/{RIG}/camera_service/status")
            if m.at >= stopped and m.data["state"] == "offline"
        ],
        10,
        "clean offline",
    )[-1]
    assert off.data["reason"] == "clean shutdown" and off.json["sequence"] > 0
    assert rig.wait_status("cam0", False, after=stopped, timeout=5)["reason"] == "service stopped"
    rig.assert_all_valid()


@pytest.mark.timeout(60)
def test_broker_restart_reconnects_resubscribes_and_republishes(camera_rig, broker):
    rig = camera_rig(["Mono8"], width=64, height=48)
    rig.trigger("before-restart")
    rig.wait_frames("before-restart", 1)
    broker.restart()  # same port; the probe reconnects by itself too
    restarted = time.monotonic()
    svc = rig.probe.wait_for(
        lambda _: [
            m
            for m in rig.probe.on_topic(f"fgc/{RIG}/camera_service/status")
            if m.at >= restarted and m.data["state"] == "online"
        ],
        30,
        "service online again after the broker restart",
    )
    assert svc
    rig.wait_status("cam0", True, after=restarted, timeout=10)
    # the trigger subscription must have been renewed on reconnect; a trigger sent before that is
    # simply lost, so repeat it (the service drops repeats of a capture id it already took)
    wait_until(
        lambda: rig.trigger("after-restart") and rig.frames("after-restart"),
        10,
        "a frame after the broker restart",
        interval=1.0,
    )
    rig.assert_all_valid()


@pytest.mark.timeout(30)
@pytest.mark.parametrize(
    "camera_extra, env, needle",
    [
        ({"exposure": 2000.0}, {}, b"[camera_service] cameras[0].exposure = 2000.0: unknown key"),
        ({"label": "cmd"}, {}, b'cameras[0].label = "cmd"'),
        ({"pixel_format": "Mono12"}, {}, b"Mono12"),
        ({}, {"FGC_BROKER__PORT": "70000"}, b'FGC_BROKER__PORT = "70000"'),
    ],
)
def test_bad_config_exits_2_naming_key_and_value(rig_config, tmp_path, camera_extra, env, needle):
    from .conftest import BINARY, camera_entry

    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built")
    entry = {**camera_entry("cam0", "127.0.0.1", "Mono8", 64, 48), **camera_extra}
    config = rig_config(camera_service={"cameras": [entry]})
    r = subprocess.run(
        [str(BINARY), "--config", str(config)], capture_output=True, timeout=20, env={**os.environ, **env}
    )
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr, r.stderr


@pytest.mark.timeout(60)
def test_service_started_before_the_broker_connects_when_it_comes(camera_rig, broker):
    rig = camera_rig(["Mono8"], width=64, height=48)
    assert rig.stack.stop("camera_service") == 0
    broker.stop()
    rig.start_service()  # no broker: it must keep trying
    time.sleep(2.5)  # the thing under test: 2.5 s without a broker, and the service is still there
    assert rig.stack.alive("camera_service")
    broker.start()
    back = time.monotonic()
    rig.probe.wait_for(
        lambda _: [
            m
            for m in rig.probe.on_topic(f"fgc/{RIG}/camera_service/status")
            if m.at >= back and m.data["state"] == "online"
        ],
        30,
        "service online",
    )
    wait_until(
        lambda: rig.trigger("late-broker") and rig.frames("late-broker"),
        15,
        "a frame once the broker came",
        interval=1.0,
    )
    rig.assert_all_valid()
