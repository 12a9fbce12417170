"""The worker as a real process against a real Mosquitto: what only a broker shows (a PUBACK that does
not come while the broker is down). The shell's behaviour, every pixel format decoded with djxl, bad
input and disk faults included, is in test_shell.py on the FakeBus; sessions and shared subscriptions
across processes in test_faults.py."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from fgc_common.schemas import store
from tests.harness.bus_probe import Probe
from tests.harness.wait import wait_until

from .helpers import asymmetric, djxl_decode, needs_djxl, write_frame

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


@pytest.mark.timeout(60)
def test_spool_file_is_kept_until_the_stored_event_is_acknowledged(broker, probe, rig_config, stack, tmp_path):
    cfg, spool_dir, _ = worker_config(rig_config, tmp_path)
    s = start_worker(stack, cfg, probe)
    # the worker may announce before the probe has reconnected: a persistent session does not miss it
    subscribed_at = time.time()
    observer = Probe(broker.host, broker.port, "fgc/rig1/image/+/stored", "fgc-test-observer", persistent=True)
    saved = broker.workdir / "mosquitto.db"
    wait_until(
        lambda: saved.exists() and saved.stat().st_mtime > subscribed_at,
        10,
        "the broker to save the observer's session",
    )
    broker.kill()
    img = asymmetric(16, 24)
    path, header = write_frame(spool_dir, "cap-nb", "cam0", img, "Mono8")
    jxl = tmp_path / "data" / "cam0" / f"{header['unix_ms']}.jxl"
    wait_until(jxl.exists, 20, "the frame encoded while the broker is down (the spool scan takes it)")
    wait_until(lambda: "no PUBACK for cap-nb" in s.log("encoder_worker"), 20, "an announcement that got no PUBACK")
    assert path.exists(), "spool file deleted without a PUBACK"
    inode = jxl.stat().st_ino
    broker.start()
    try:
        msg = observer.wait_type("fgc.image.stored.v1", timeout=40)[0]
        assert not observer.check()
    finally:
        observer.close()
    check_stored(msg, header, img, tmp_path)
    assert jxl.stat().st_ino == inode, "the retry encoded and wrote the file again instead of only announcing"
    wait_until(lambda: not path.exists(), 5, "the spool file deleted after the PUBACK")


def _thread_nice(pid: int) -> dict[str, int]:
    """Niceness of every thread of a process (Linux keeps one per thread), by thread name."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        stat = (task / "stat").read_text()
        fields = stat[stat.rindex(")") + 2 :].split()
        out[f"{(task / 'comm').read_text().strip()}:{task.name}"] = int(fields[16])  # field 19: nice
    return out


def test_every_thread_of_the_worker_runs_at_the_configured_niceness(probe, rig_config, stack, tmp_path):
    """libjxl's threads live for one encode; they are started by the niced threads, so they inherit it."""
    cfg, spool_dir, _ = worker_config(rig_config, tmp_path, nice=7, threads=2)
    s = start_worker(stack, cfg, probe)
    img = asymmetric(512, 512)
    write_frame(spool_dir, "cap-nice", "cam0", img, "Mono8")
    stored(probe, 1)
    nice = _thread_nice(s.procs["encoder_worker"].pid)
    assert len(nice) >= 3, f"expected the main, the paho and the worker thread at least, saw {sorted(nice)}"
    assert set(nice.values()) == {7}, f"threads not at nice 7: {nice}"
