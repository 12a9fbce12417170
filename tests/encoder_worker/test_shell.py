"""The encoder-worker's shell without a broker: which spool paths a frame event may name, config errors
at start, and the whole shell on the FakeBus with real spool files and real libjxl: frame event in ->
exact stored event or error out, the spool file kept until the PUBACK, retries until a fault is fixed.
The worker thread is the real one, so the test waits on the fake broker (a condition) and the files."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from encoder_worker import spool
from encoder_worker.config import EncoderWorkerSettings
from encoder_worker.files import Claim
from encoder_worker.service import BadFrameEvent, EncoderWorker, build, bus_options, service_name, spool_file_for
from fgc_common.envelope import make_envelope
from fgc_common.registry import ErrorCode, EventType
from fgc_testing.fakebus import FakeBroker, FakeBus
from tests.harness.broker import REPO
from tests.harness.fakes import client, service_config
from tests.harness.wait import wait_until

from .helpers import asymmetric, djxl_decode, frame_event, needs_djxl, write_frame

T = EventType
FAST = {
    "publish_timeout_s": 0.5,
    "retry_initial_s": 0.2,
    "retry_max_s": 0.5,
    "rescan_s": 0.5,
    "orphan_age_s": 1.0,
    "thumbnail_px": 64,
}


def _event(path, capture_id="c1", label="cam0"):
    return {"capture_id": capture_id, "label": label, "spool_path": str(path)}


def test_spool_paths_inside_the_spool_dir_with_the_right_name_only(tmp_path):
    spool_dir = tmp_path / "spool"
    spool_dir.mkdir()
    (tmp_path / "outside").mkdir()
    assert spool_file_for(_event(spool_dir / "c1.cam0.frame"), spool_dir) == spool_dir.resolve() / "c1.cam0.frame"
    os.symlink(tmp_path / "outside", spool_dir / "link")
    bad = [
        spool_dir / "c2.cam0.frame",  # another capture's file
        spool_dir / "c1.cam1.frame",  # another camera's file
        spool_dir / "rejected" / "c1.cam0.frame",  # a file set aside
        spool_dir / ".." / "outside" / "c1.cam0.frame",  # climbs out
        spool_dir / "link" / "c1.cam0.frame",  # a symlink out
        tmp_path / "c1.cam0.frame",
        "/etc/passwd",
        "c1.cam0.frame",
    ]
    for path in bad:
        with pytest.raises(BadFrameEvent) as exc:
            spool_file_for(_event(path), spool_dir)
        assert exc.value.code == "encoder.bad_spool_path", path


def test_relative_spool_paths_resolve_against_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "run" / "spool").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert (
        spool_file_for(_event("run/spool/c1.cam0.frame"), tmp_path / "run" / "spool").parent
        == (tmp_path / "run" / "spool").resolve()
    )


@pytest.mark.parametrize(
    "env,needle",
    [
        ({"FGC_ENCODER_WORKER__EFFORT": "0"}, "[encoder_worker] effort"),
        ({"FGC_ENCODER_WORKER__THREADS": "many"}, "[encoder_worker] threads"),
        ({"FGC_ENCODER_WORKER__INSTANCE": "a/b"}, "instance 'a/b'"),
    ],
)
def test_a_bad_config_value_stops_the_process_naming_the_key(env, needle):
    r = subprocess.run(
        [sys.executable, "-m", "encoder_worker", "--config", str(REPO / "config" / "sim.toml")],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=30,
        cwd=REPO,
    )
    assert r.returncode == 2
    assert needle in r.stderr, r.stderr


def test_a_symlinked_spool_dir_names_each_file_one_way(tmp_path):
    real = tmp_path / "tmpfs-spool"
    real.mkdir()
    os.symlink(real, tmp_path / "spool")
    via_link = spool_file_for(_event(tmp_path / "spool" / "c1.cam0.frame"), tmp_path / "spool")
    via_real = spool_file_for(_event(real / "c1.cam0.frame"), tmp_path / "spool")
    assert via_link == via_real == real.resolve() / "c1.cam0.frame"


class Worker:
    """One worker instance ("t1") on the fake broker, its spool and output under tmp_path."""

    def __init__(self, broker: FakeBroker, tmp_path: Path, **settings):
        self.spool_dir = tmp_path / "spool"
        self.output_dir = Path(settings.pop("output_dir", tmp_path / "data"))
        s = EncoderWorkerSettings(
            **{**FAST, "spool_dir": str(self.spool_dir), "output_dir": str(self.output_dir), "instance": "t1"},
            **settings,
        )
        cfg = service_config("encoder_worker", s)
        self.name = service_name("t1")
        self.broker = broker
        self.w = EncoderWorker(
            cfg, bus=FakeBus(broker, "rig1", self.name, options=bus_options(cfg, cfg.service.instance_id))
        )
        self.cameras = client(broker, "camera_service")
        self.spool_dir.mkdir(parents=True, exist_ok=True)

    def announce(self, path: Path, header: dict, **override) -> None:
        data = {**frame_event(path, header), **override}
        self.cameras.publish(T.CAMERA_FRAME, data, label=header["label"])

    def out(self, event_type: str | None = None) -> list:
        return [m for m in self.broker.sent_by(self.name, event_type) if m.type != T.SERVICE_STATUS]

    def wait_out(self, n: int, what: str, event_type: str | None = None, timeout: float = 30.0) -> list:
        self.broker.wait_for(lambda: len(self.out(event_type)) >= n, timeout, what)
        return self.out(event_type)


@pytest.fixture
def worker(fake_broker, tmp_path):
    made: list[Worker] = []

    def make(**settings) -> Worker:
        w = Worker(fake_broker, tmp_path, **settings)
        made.append(w)
        return w

    yield make
    for w in made:
        w.w.stop()


def check_stored(msg, header: dict, img, tmp_path: Path, lossless: bool = True) -> np.ndarray:
    d = msg.data
    assert msg.topic == f"fgc/rig1/image/{header['label']}/stored" and (msg.qos, msg.retain) == (1, False)
    for key in ("capture_id", "label", "unix_ms", "yaw_deg", "pitch_deg", "frame_id"):
        assert d[key] == header[key], key
    assert (d["width"], d["height"], d["worker"]) == (header["height"], header["width"], "t1")
    path = Path(d["path"])
    assert path == tmp_path / "data" / header["label"] / f"{header['unix_ms']}.jxl"
    assert d["bytes"] == path.stat().st_size and d["lossless"] is lossless
    assert Path(d["thumbnail_path"]).stat().st_size > 0
    decoded = djxl_decode(path, tmp_path)
    if lossless:
        assert np.array_equal(decoded, np.rot90(img, 1)), f"{header['pixel_format']} differs after decoding"
    return decoded


@needs_djxl
def test_every_pixel_format_becomes_one_stored_event_and_a_pixel_exact_file(worker, tmp_path):
    w = worker()
    w.w.start()
    frames = {}
    for i, (fmt, dtype, ch) in enumerate(
        [("Mono8", np.uint8, 0), ("Mono16", np.uint16, 0), ("RGB8", np.uint8, 3), ("BayerRG8", np.uint8, 0)]
    ):
        img = asymmetric(48 + i, 64, dtype, ch, seed=i)
        path, header = write_frame(
            w.spool_dir,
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
        w.announce(path, header)
    out = w.wait_out(4, "4 stored events")
    assert [(m.type, m.data["capture_id"]) for m in out] == [(T.IMAGE_STORED, f"cap-{i}") for i in range(4)]
    for msg in out:
        path, header, img = frames[msg.data["capture_id"]]
        check_stored(msg, header, img, tmp_path)
        wait_until(lambda: not path.exists(), 5, f"{path.name} deleted after its PUBACK")
    bayer = out[3].data
    assert (bayer["pixel_format"], bayer["source_pixel_format"]) == ("BayerGB8", "BayerRG8")  # even width


@needs_djxl
def test_source_sha256_is_the_hash_of_the_spool_payload_as_the_file_holds_it(worker, tmp_path):
    """A file written rotated (as the camera-service does) and one as delivered (version 1): each CamEvent's
    source_sha256 is the sha256 of that file's pixel bytes, and both store the same image."""
    w = worker()
    w.w.start()
    img = asymmetric(30, 44, seed=7)
    header, payload = spool.rotated_file("cap-r", "cam0", img, "Mono8", unix_ms=1_797_140_000_000)
    rotated = spool.write(w.spool_dir, header, payload)
    w.announce(rotated, header)
    delivered, header_v1 = write_frame(w.spool_dir, "cap-d", "cam1", img, "Mono8", unix_ms=1_797_140_000_001)
    w.announce(delivered, header_v1)
    by_capture = {m.data["capture_id"]: m for m in w.wait_out(2, "2 stored events")}
    assert by_capture["cap-r"].data["source_sha256"] == hashlib.sha256(payload).hexdigest()
    assert by_capture["cap-d"].data["source_sha256"] == hashlib.sha256(spool.pixel_bytes(img, "Mono8")).hexdigest()
    decoded = [djxl_decode(Path(by_capture[c].data["path"]), tmp_path) for c in ("cap-r", "cap-d")]
    assert np.array_equal(decoded[0], np.rot90(img, 1)) and np.array_equal(decoded[1], np.rot90(img, 1))


@needs_djxl
def test_lossy_mode_is_within_tolerance(worker, tmp_path):
    w = worker(lossless=False, distance=1.0, effort=3)
    w.w.start()
    y, x = np.mgrid[0:120, 0:160]
    img = ((np.sin(x / 11.0) + np.cos(y / 8.0)) * 60 + 128).astype(np.uint8)
    path, header = write_frame(w.spool_dir, "cap-l", "cam0", img, "Mono8")
    w.announce(path, header)
    (msg,) = w.wait_out(1, "the stored event")
    decoded = check_stored(msg, header, img, tmp_path, lossless=False).astype(float)
    assert msg.data["distance"] == 1.0 and msg.data["bytes"] < img.size
    mse = np.mean((decoded - np.rot90(img, 1)) ** 2)
    assert 10 * np.log10(255.0**2 / mse) > 35.0


def test_leftover_spool_files_are_encoded_at_start_oldest_first(worker, tmp_path):
    w = worker()
    for i in range(5):
        path, _ = write_frame(
            w.spool_dir, f"old-{i}", "cam0", asymmetric(20, 30, seed=i), "Mono8", unix_ms=1_797_000_000_000 + i
        )
        os.utime(path, (1_000_000 + i, 1_000_000 + i))
    (w.spool_dir / ".half.cam0.frame.tmp").write_bytes(b"FGCSPL01")  # a camera crash mid-write: ignored
    w.w.start()
    out = w.wait_out(5, "5 stored events")
    assert [m.data["capture_id"] for m in out] == [f"old-{i}" for i in range(5)]
    wait_until(
        lambda: sorted(p.name for p in w.spool_dir.iterdir()) == [".half.cam0.frame.tmp"], 5, "the spool emptied"
    )


def test_bad_frame_events_and_corrupt_files_get_exact_errors_and_the_worker_carries_on(worker, fake_broker, tmp_path):
    w = worker()
    w.w.start()
    topic = "fgc/rig1/camera/cam0/frame"
    img = asymmetric(16, 24)
    header = spool.make_header("cap-x", "cam0", img, "Mono8")
    good = frame_event(w.spool_dir / "cap-x.cam0.frame", header)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    spool.write(outside, header, spool.pixel_bytes(img, "Mono8"))

    def replies(send) -> list[tuple]:
        before = len(w.out())
        send()
        return [(m.type, m.data["code"], m.data.get("capture_id")) for m in w.out()[before:]]

    assert replies(lambda: fake_broker.inject(topic, b"{not json")) == [(T.ERROR, ErrorCode.INPUT_MALFORMED_JSON, None)]
    bad_label = make_envelope("fgc/rig1/camera_service", T.CAMERA_FRAME, {**good, "label": "../cam0"}, 9)
    assert replies(lambda: fake_broker.inject(topic, json.dumps(bad_label))) == [
        (T.ERROR, ErrorCode.INPUT_INVALID_DATA, None)
    ]
    for bad_path in (
        outside / "cap-x.cam0.frame",
        w.spool_dir / "../elsewhere/cap-x.cam0.frame",
        w.spool_dir / "other.cam0.frame",
    ):
        assert replies(lambda: w.announce(bad_path, header, spool_path=str(bad_path))) == [
            (T.ERROR, ErrorCode.ENCODER_BAD_SPOOL_PATH, "cap-x")
        ], bad_path
    assert replies(lambda: w.announce(w.spool_dir / "cap-x.cam0.frame", header)) == []  # no such file: a no-op

    # corrupt spool files: moved aside and reported, never deleted
    whole = spool.serialize(header, spool.pixel_bytes(img, "Mono8"))
    (w.spool_dir / "cut.cam0.frame").write_bytes(whole[:-10])
    (w.spool_dir / "mixed.cam0.frame").write_bytes(whole)  # the header says cap-x: not this file's capture
    for name in ("cut", "mixed"):
        w.announce(
            w.spool_dir / f"{name}.cam0.frame",
            header,
            capture_id=name,
            spool_path=str(w.spool_dir / f"{name}.cam0.frame"),
        )
    errs = w.wait_out(7, "two spool errors", T.ERROR)[5:]
    assert {e.data["message"].split(":")[0]: e.data["code"] for e in errs} == {
        "cut.cam0.frame": ErrorCode.SPOOL_TRUNCATED,
        "mixed.cam0.frame": ErrorCode.SPOOL_BAD_HEADER,
    }
    rejected = w.spool_dir / "rejected"
    assert sorted(p.name for p in rejected.iterdir()) == ["cut.cam0.frame", "mixed.cam0.frame"]
    assert (rejected / "cut.cam0.frame").read_bytes() == whole[:-10]

    path, header = write_frame(w.spool_dir, "cap-ok", "cam0", img, "Mono8", unix_ms=1_797_000_000_999)
    w.announce(path, header)
    assert w.wait_out(1, "the good frame stored", T.IMAGE_STORED)[0].data["capture_id"] == "cap-ok"


@needs_djxl
def test_the_spool_mapping_is_closed_before_the_file_is_deleted_or_moved(worker, tmp_path, monkeypatch):
    seen: dict[str, list[str]] = {}  # spool file -> this process's mappings of it when it was deleted/moved

    def watched(original):
        def call(claim: Claim):
            seen[claim.path.name] = [
                line for line in Path("/proc/self/maps").read_text().splitlines() if claim.path.name in line
            ]
            return original(claim)

        return call

    monkeypatch.setattr(Claim, "delete", watched(Claim.delete))
    monkeypatch.setattr(Claim, "reject", watched(Claim.reject))
    w = worker()
    w.w.start()
    img = asymmetric(64, 80)
    for i in range(3):
        path, header = write_frame(w.spool_dir, f"cap-m{i}", "cam0", img, "Mono8", unix_ms=1_797_000_000_100 + i)
        w.announce(path, header)
    cut = w.spool_dir / "cut.cam0.frame"
    cut.write_bytes(spool.serialize(header, spool.pixel_bytes(img, "Mono8"))[:-10])
    w.announce(cut, header, capture_id="cut", spool_path=str(cut))
    w.wait_out(3, "three frames stored", T.IMAGE_STORED)
    w.wait_out(1, "the cut file rejected", T.ERROR)
    wait_until(lambda: len(seen) == 4, 5, "three deletes and a reject")
    assert seen == {
        name: [] for name in ("cap-m0.cam0.frame", "cap-m1.cam0.frame", "cap-m2.cam0.frame", "cut.cam0.frame")
    }
    assert [m.data["capture_id"] for m in w.out(T.IMAGE_STORED)] == ["cap-m0", "cap-m1", "cap-m2"]


def test_the_spool_file_is_kept_until_the_puback_and_a_retry_only_announces(worker, fake_broker, tmp_path):
    w = worker()
    fake_broker.withhold_pubacks = True  # the broker gets the stored event, but its PUBACK never comes back
    w.w.start()
    path, header = write_frame(w.spool_dir, "cap-nb", "cam0", asymmetric(16, 24), "Mono8")
    w.announce(path, header)
    w.wait_out(2, "the stored event announced twice without a PUBACK", T.IMAGE_STORED)
    jxl = tmp_path / "data" / "cam0" / f"{header['unix_ms']}.jxl"
    inode = jxl.stat().st_ino
    assert path.exists(), "spool file deleted without a PUBACK"
    fake_broker.withhold_pubacks = False
    n = len(w.out(T.IMAGE_STORED))
    w.wait_out(n + 1, "the announcement that gets its PUBACK", T.IMAGE_STORED)
    wait_until(lambda: not path.exists(), 5, "the spool file deleted after the PUBACK")
    assert jxl.stat().st_ino == inode, "a retry encoded and wrote the file again instead of only announcing"
    assert len({m.data["path"] for m in w.out(T.IMAGE_STORED)}) == 1 and not w.out(T.ERROR)


def test_unwritable_output_is_an_error_and_retried_until_fixed(worker, tmp_path):
    blocker = tmp_path / "blocker"  # a path under a regular file cannot be created, even by root
    blocker.write_text("not a directory")
    w = worker(output_dir=str(blocker / "data"))
    w.w.start()
    img = asymmetric(16, 24)
    path, header = write_frame(w.spool_dir, "cap-w", "cam0", img, "Mono8")
    w.announce(path, header)
    errs = w.wait_out(2, "a write error and at least one retry", T.ERROR)
    assert {(e.data["code"], e.data["capture_id"]) for e in errs} == {(ErrorCode.ENCODER_WRITE_FAILED, "cap-w")}
    assert "frame kept" in errs[0].data["message"] and path.exists() and not w.out(T.IMAGE_STORED)
    blocker.unlink()  # the operator frees the disk
    blocker.mkdir()
    (msg,) = w.wait_out(1, "the frame stored after the fix", T.IMAGE_STORED)
    assert Path(msg.data["path"]) == blocker / "data" / "cam0" / f"{header['unix_ms']}.jxl"
    wait_until(lambda: not path.exists(), 5, "the spool file deleted")


def _mount_tmpfs(where: Path, size: str) -> bool:
    where.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    return (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True
        ).returncode
        == 0
    )


def test_full_disk_is_an_error_leaves_no_partial_file_and_recovers(worker, tmp_path):
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "64k"):
        pytest.skip("needs root and tmpfs mounts to make a full disk")
    try:
        w = worker(output_dir=str(disk))
        w.w.start()
        img = asymmetric(300, 400, seed=3)  # noise: ~120 kB even lossless, more than the disk holds
        path, header = write_frame(w.spool_dir, "cap-full", "cam0", img, "Mono8")
        w.announce(path, header)
        err = w.wait_out(1, "the write error", T.ERROR)[0]
        assert err.data["code"] == ErrorCode.ENCODER_WRITE_FAILED and "No space left" in err.data["message"]
        assert path.exists()
        assert [p.name for p in (disk / "cam0").iterdir()] == [], "a partial file was left on the full disk"
        subprocess.run(["mount", "-o", "remount,size=8m", str(disk)], check=True)
        (msg,) = w.wait_out(1, "the frame stored once there is room", T.IMAGE_STORED)
        assert Path(msg.data["path"]).stat().st_size == msg.data["bytes"]
        wait_until(lambda: not path.exists(), 5, "the spool file deleted")
        w.w.stop()
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_workers_sharing_the_subscription_each_take_a_frame_once(fake_broker, tmp_path):
    spool_dir = tmp_path / "spool"
    workers = []
    for inst in ("w1", "w2"):
        s = EncoderWorkerSettings(
            **{**FAST, "spool_dir": str(spool_dir), "output_dir": str(tmp_path / "data"), "instance": inst}
        )
        cfg = service_config("encoder_worker", s)
        workers.append(
            EncoderWorker(
                cfg,
                bus=FakeBus(fake_broker, "rig1", service_name(inst), options=bus_options(cfg, cfg.service.instance_id)),
            )
        )
    for wk in workers:
        wk.start()
    try:
        cameras = client(fake_broker, "camera_service")
        for i in range(6):
            path, header = write_frame(
                spool_dir, f"cap-{i}", "cam0", asymmetric(16, 24, seed=i), "Mono8", unix_ms=1_797_000_000_000 + i
            )
            cameras.publish(T.CAMERA_FRAME, frame_event(path, header), label="cam0")
        stored = lambda: [m for m in fake_broker.sent if m.type == T.IMAGE_STORED]  # noqa: E731
        fake_broker.wait_for(lambda: len(stored()) >= 6, 30, "6 stored events")
        by_worker = sorted((m.data["worker"], m.data["capture_id"]) for m in stored())
        assert by_worker == [
            ("w1", "cap-0"),
            ("w1", "cap-2"),
            ("w1", "cap-4"),
            ("w2", "cap-1"),
            ("w2", "cap-3"),
            ("w2", "cap-5"),
        ]
    finally:
        for wk in workers:
            wk.stop()


def test_build_takes_the_bus_it_is_given(fake_broker, tmp_path):
    cfg = service_config("encoder_worker", EncoderWorkerSettings(spool_dir=str(tmp_path), instance="t1"))
    bus = FakeBus(fake_broker, "rig1", service_name("t1"), options=bus_options(cfg, cfg.service.instance_id))
    assert build(cfg, bus=bus).bus is bus
