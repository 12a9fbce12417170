"""The worker as a real process against a real Mosquitto and real libjxl; .jxl files checked with djxl."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from encoder_worker import spool
from fgc_common.schemas import store

from .helpers import SessionObserver, asymmetric, djxl_decode, frame_event, needs_djxl, write_frame

pytestmark = [pytest.mark.integration, needs_djxl]

FRAME_TOPIC = "fgc/rig1/camera/{label}/frame"
FAST = {
    "publish_timeout_s": 2.0,
    "retry_initial_s": 0.3,
    "retry_max_s": 1.0,
    "rescan_s": 0.5,
    "orphan_age_s": 1.0,
    "thumbnail_px": 64,
}


def worker_config(rig_config, tmp_path, name="rig.toml", **extra):
    cfg = rig_config(name, encoder_worker={**FAST, "instance": "t1", **extra})
    return cfg, tmp_path / "run" / "spool", Path(extra.get("output_dir", tmp_path / "data"))


def start_worker(stack, cfg, probe, name="encoder_worker", instance="t1"):
    s = stack(cfg)
    if name == "encoder_worker":
        s.start(name)
    else:
        import sys

        s.start(name, command=[sys.executable, "-m", "encoder_worker", "--config", str(cfg)])
    probe.wait_type(
        "fgc.service.status.v1",
        timeout=15,
        where=lambda m: (
            m.topic == f"fgc/rig1/encoder_worker_{instance}/status"
            and m.data["state"] == "online"
            and m.data.get("instance") == instance
            and m.data.get("pid") == s.procs[name].pid
        ),
    )
    return s


def stored(probe, count, timeout=30, **kw):
    return probe.wait_type("fgc.image.stored.v1", count=count, timeout=timeout, **kw)


def errors(probe, code):
    return [m for m in probe.of_type("fgc.error.v1") if m.data["code"] == code]


def check_stored(msg, header, img, tmp_path, lossless=True):
    """One stored event against its frame: schema, fields, the file decoded by djxl, the thumbnail."""
    store().validate_event(msg.json)
    d = msg.data
    assert msg.topic == f"fgc/rig1/image/{header['label']}/stored"
    for key in ("capture_id", "label", "unix_ms", "yaw_deg", "pitch_deg", "frame_id"):
        assert d[key] == header[key], key
    assert (d["width"], d["height"]) == (header["height"], header["width"])
    path = Path(d["path"])
    assert path == tmp_path / "data" / header["label"] / f"{header['unix_ms']}.jxl"
    assert d["bytes"] == path.stat().st_size and d["lossless"] is lossless
    assert Path(d["thumbnail_path"]).stat().st_size > 0
    decoded = djxl_decode(path, tmp_path)
    if lossless:
        assert np.array_equal(decoded, np.rot90(img, 1)), f"{header['pixel_format']} differs after decoding"
    return decoded


@pytest.mark.timeout(90)
def test_every_pixel_format_round_trips_pixel_exact(broker, probe, rig_config, stack, tmp_path):
    cfg, spool_dir, _ = worker_config(rig_config, tmp_path)
    start_worker(stack, cfg, probe)
    frames = {}
    for i, (fmt, dtype, ch) in enumerate(
        [("Mono8", np.uint8, 0), ("Mono16", np.uint16, 0), ("RGB8", np.uint8, 3), ("BayerRG8", np.uint8, 0)]
    ):
        img = asymmetric(48 + i, 64, dtype, ch, seed=i)
        path, header = write_frame(
            spool_dir,
            f"cap-{i}",
            f"cam{i}",
            img,
            fmt,
            unix_ms=1_797_130_000_000 + i,
            yaw_deg=10.5 * i,
            pitch_deg=-2.25 * i,
            frame_id=100 + i,
        )
        frames[header["capture_id"]] = (path, header, img)
        probe.send(FRAME_TOPIC.format(label=header["label"]), "fgc.camera.frame.v1", frame_event(path, header))
    got = stored(probe, 4)
    for msg in got:
        path, header, img = frames[msg.data["capture_id"]]
        check_stored(msg, header, img, tmp_path)
        assert not path.exists(), "spool file kept after the stored event"
    bayer = next(m for m in got if m.data["capture_id"] == "cap-3").data
    assert (bayer["pixel_format"], bayer["source_pixel_format"]) == ("BayerGB8", "BayerRG8")  # even width
    assert not probe.of_type("fgc.error.v1")


@pytest.mark.timeout(60)
def test_lossy_mode_is_within_tolerance(broker, probe, rig_config, stack, tmp_path):
    cfg, spool_dir, _ = worker_config(rig_config, tmp_path, lossless=False, distance=1.0, effort=3)
    start_worker(stack, cfg, probe)
    y, x = np.mgrid[0:120, 0:160]
    img = ((np.sin(x / 11.0) + np.cos(y / 8.0)) * 60 + 128).astype(np.uint8)
    path, header = write_frame(spool_dir, "cap-l", "cam0", img, "Mono8")
    probe.send(FRAME_TOPIC.format(label="cam0"), "fgc.camera.frame.v1", frame_event(path, header))
    msg = stored(probe, 1)[0]
    decoded = check_stored(msg, header, img, tmp_path, lossless=False).astype(float)
    assert msg.data["distance"] == 1.0 and msg.data["bytes"] < img.size
    mse = np.mean((decoded - np.rot90(img, 1)) ** 2)
    assert 10 * np.log10(255.0**2 / mse) > 35.0


@pytest.mark.timeout(60)
def test_leftover_spool_files_are_encoded_at_start_oldest_first(broker, probe, rig_config, stack, tmp_path):
    cfg, spool_dir, _ = worker_config(rig_config, tmp_path)
    frames = {}
    for i in range(5):
        img = asymmetric(20, 30, seed=i)
        path, header = write_frame(spool_dir, f"old-{i}", "cam0", img, "Mono8", unix_ms=1_797_000_000_000 + i)
        os.utime(path, (1_000_000 + i, 1_000_000 + i))
        frames[header["capture_id"]] = (path, header, img)
    (spool_dir / ".half.cam0.frame.tmp").write_bytes(b"FGCSPL01")  # a camera crash mid-write: ignored
    start_worker(stack, cfg, probe)
    got = stored(probe, 5)
    assert [m.data["capture_id"] for m in got] == [f"old-{i}" for i in range(5)]
    for msg in got:
        path, header, img = frames[msg.data["capture_id"]]
        check_stored(msg, header, img, tmp_path)
    assert sorted(p.name for p in spool_dir.iterdir()) == [".half.cam0.frame.tmp"]


@pytest.mark.timeout(60)
def test_spool_file_is_kept_until_the_stored_event_is_acknowledged(broker, probe, rig_config, stack, tmp_path):
    cfg, spool_dir, _ = worker_config(rig_config, tmp_path)
    start_worker(stack, cfg, probe)
    # the worker may announce before the probe has reconnected: a persistent session does not miss it
    observer = SessionObserver(broker.host, broker.port, "fgc/rig1/image/+/stored")
    time.sleep(1.5)  # let the broker save the observer's session (autosave) before it is killed
    broker.kill()
    img = asymmetric(16, 24)
    path, header = write_frame(spool_dir, "cap-nb", "cam0", img, "Mono8")
    jxl = tmp_path / "data" / "cam0" / f"{header['unix_ms']}.jxl"
    deadline = time.monotonic() + 20
    while not jxl.exists() and time.monotonic() < deadline:  # the spool scan takes it; no broker to ack
        time.sleep(0.1)
    assert jxl.exists(), "frame never encoded while the broker was down"
    time.sleep(3.0)  # longer than publish_timeout_s: at least one announce attempt failed
    assert path.exists(), "spool file deleted without a PUBACK"
    inode = jxl.stat().st_ino
    broker.start()
    try:
        msg = observer.wait(1, timeout=40)[0]
    finally:
        observer.close()
    check_stored(msg, header, img, tmp_path)
    assert jxl.stat().st_ino == inode, "the retry encoded and wrote the file again instead of only announcing"
    for _ in range(50):
        if not path.exists():
            break
        time.sleep(0.1)
    assert not path.exists()


@pytest.mark.timeout(60)
def test_unwritable_output_is_an_error_and_retried_until_fixed(broker, probe, rig_config, stack, tmp_path):
    # a path under a regular file cannot be created even by root (chmod alone does not stop root)
    blocker = tmp_path / "blocker"
    blocker.write_text("not a directory")
    cfg, spool_dir, _ = worker_config(rig_config, tmp_path, output_dir=str(blocker / "data"))
    start_worker(stack, cfg, probe)
    img = asymmetric(16, 24)
    path, header = write_frame(spool_dir, "cap-w", "cam0", img, "Mono8")
    probe.send(FRAME_TOPIC.format(label="cam0"), "fgc.camera.frame.v1", frame_event(path, header))
    probe.wait_for(
        lambda _: len(errors(probe, "encoder.write_failed")) >= 2,
        timeout=20,
        what="a write error and at least one retry",
    )
    err = errors(probe, "encoder.write_failed")[0]
    store().validate_event(err.json)
    assert err.data["capture_id"] == "cap-w" and "frame kept" in err.data["message"]
    assert path.exists() and not probe.of_type("fgc.image.stored.v1")
    blocker.unlink()  # the operator frees the disk
    blocker.mkdir()
    msg = stored(probe, 1, timeout=20)[0]
    assert Path(msg.data["path"]) == blocker / "data" / "cam0" / f"{header['unix_ms']}.jxl"
    assert np.array_equal(djxl_decode(Path(msg.data["path"]), tmp_path), np.rot90(img, 1))
    probe.wait_for(lambda _: not path.exists(), timeout=10, what="the spool file deleted")


@pytest.mark.timeout(60)
def test_bad_frame_events_and_corrupt_files_are_errors_and_the_worker_carries_on(
    broker, probe, rig_config, stack, tmp_path
):
    cfg, spool_dir, _ = worker_config(rig_config, tmp_path)
    s = start_worker(stack, cfg, probe)
    topic = FRAME_TOPIC.format(label="cam0")
    img = asymmetric(16, 24)
    header = spool.make_header("cap-x", "cam0", img, "Mono8")
    good = frame_event(spool_dir / "cap-x.cam0.frame", header)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    spool.write(outside, header, spool.pixel_bytes(img, "Mono8"))
    probe.send_raw(topic, b"{not json")
    probe.send(topic, "fgc.camera.frame.v1", {**good, "width": 0})  # schema
    probe.send(topic, "fgc.camera.frame.v1", {**good, "label": "../cam0"})  # path-like label
    probe.send(topic, "fgc.camera.frame.v1", {**good, "spool_path": str(outside / "cap-x.cam0.frame")})
    probe.send(topic, "fgc.camera.frame.v1", {**good, "spool_path": str(spool_dir / "../elsewhere/cap-x.cam0.frame")})
    probe.send(topic, "fgc.camera.frame.v1", {**good, "spool_path": str(spool_dir / "other.cam0.frame")})
    probe.send(topic, "fgc.camera.frame.v1", good)  # its spool file does not exist: a no-op, not an error
    codes = [e.data["code"] for e in probe.wait_type("fgc.error.v1", count=6)]
    assert codes == [
        "input.malformed_json",
        "input.invalid_data",
        "input.invalid_data",
        "encoder.bad_spool_path",
        "encoder.bad_spool_path",
        "encoder.bad_spool_path",
    ]
    # corrupt spool files: moved aside, reported, never deleted
    whole = spool.serialize(header, spool.pixel_bytes(img, "Mono8"))
    (spool_dir / "cut.cam0.frame").write_bytes(whole[:-10])
    (spool_dir / "mixed.cam0.frame").write_bytes(whole)  # header says cap-x: not this file's capture
    for name in ("cut", "mixed"):
        probe.send(
            topic,
            "fgc.camera.frame.v1",
            {**good, "capture_id": name, "spool_path": str(spool_dir / f"{name}.cam0.frame")},
        )
    probe.wait_for(lambda _: len(probe.of_type("fgc.error.v1")) >= 8, what="two spool errors")
    spool_errors = {e.data["message"].split(":")[0]: e.data["code"] for e in probe.of_type("fgc.error.v1")[6:]}
    assert spool_errors == {"cut.cam0.frame": "spool.truncated", "mixed.cam0.frame": "spool.bad_header"}
    rejected = spool_dir / "rejected"
    assert sorted(p.name for p in rejected.iterdir()) == ["cut.cam0.frame", "mixed.cam0.frame"]
    assert (rejected / "cut.cam0.frame").read_bytes() == whole[:-10]
    # still alive and working
    path, header = write_frame(spool_dir, "cap-ok", "cam0", img, "Mono8", unix_ms=1_797_000_000_999)
    probe.send(topic, "fgc.camera.frame.v1", frame_event(path, header))
    msg = stored(probe, 1)[0]
    assert msg.data["capture_id"] == "cap-ok"
    assert s.alive("encoder_worker")
    assert len(probe.of_type("fgc.image.stored.v1")) == 1
    for e in probe.of_type("fgc.error.v1"):
        store().validate_event(e.json)


def _mount_tmpfs(where: Path, size: str) -> bool:
    import subprocess

    where.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    return (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True
        ).returncode
        == 0
    )


@pytest.mark.timeout(60)
def test_full_disk_is_an_error_leaves_no_partial_file_and_recovers(broker, probe, rig_config, stack, tmp_path):
    import subprocess

    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "64k"):
        pytest.skip("needs root and tmpfs mounts to make a full disk")
    try:
        cfg, spool_dir, _ = worker_config(rig_config, tmp_path, output_dir=str(disk))
        start_worker(stack, cfg, probe)
        img = asymmetric(300, 400, seed=3)  # noise: ~120 kB even lossless, more than the disk holds
        path, header = write_frame(spool_dir, "cap-full", "cam0", img, "Mono8")
        probe.send(FRAME_TOPIC.format(label="cam0"), "fgc.camera.frame.v1", frame_event(path, header))
        err = probe.wait_type("fgc.error.v1", where=lambda m: m.data["code"] == "encoder.write_failed")[0]
        assert "No space left" in err.data["message"]
        assert path.exists()
        assert [p.name for p in (disk / "cam0").iterdir()] == [], "a partial file was left on the full disk"
        subprocess.run(["mount", "-o", "remount,size=8m", str(disk)], check=True)
        msg = stored(probe, 1, timeout=20)[0]
        assert np.array_equal(djxl_decode(Path(msg.data["path"]), tmp_path), np.rot90(img, 1))
        probe.wait_for(lambda _: not path.exists(), timeout=10, what="the spool file deleted")
    finally:
        # lazy: the worker (stopped by the stack fixture after this) may still hold the directory
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)
