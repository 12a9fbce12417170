"""Several workers sharing the frame subscription, and a worker SIGKILLed mid-run: nothing lost or forked."""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
import pytest

from .helpers import asymmetric, djxl_decode, frame_event, needs_djxl, write_frame
from .test_integration import FAST, FRAME_TOPIC, start_worker

pytestmark = [pytest.mark.integration, needs_djxl]

LABELS = ("cam0", "cam1", "cam2", "cam3")


def produce(probe, spool_dir: Path, n: int, start: int = 0, shape=(60, 80)) -> dict[str, tuple[dict, np.ndarray]]:
    """n captures across the four labels, written to the spool then announced like the camera-service."""
    frames = {}
    for i in range(start, start + n):
        label = LABELS[i % 4]
        img = asymmetric(*shape, seed=i)
        path, header = write_frame(
            spool_dir,
            f"cap-{i:04d}",
            label,
            img,
            "Mono8",
            unix_ms=1_797_130_000_000 + i * 10,
            yaw_deg=float(i),
            pitch_deg=-float(i) / 4,
        )
        frames[header["capture_id"]] = (header, img)
        probe.send(FRAME_TOPIC.format(label=label), "fgc.camera.frame.v1", frame_event(path, header))
    return frames


def check_all_stored(probe, frames, tmp_path, sample_every: int = 1) -> dict[str, set[str]]:
    """Every capture stored, each into exactly one path; decode a sample with djxl. Returns paths by capture."""
    paths: dict[str, set[str]] = collections.defaultdict(set)
    for m in probe.of_type("fgc.image.stored.v1"):
        paths[m.data["capture_id"]].add(m.data["path"])
    assert set(paths) == set(frames), f"missing: {sorted(set(frames) - set(paths))}"
    forked = {c: p for c, p in paths.items() if len(p) != 1}
    assert not forked, f"captures stored into more than one file: {forked}"
    for i, cid in enumerate(sorted(frames)):
        header, img = frames[cid]
        path = Path(next(iter(paths[cid])))
        assert path == tmp_path / "data" / header["label"] / f"{header['unix_ms']}.jxl"
        if i % sample_every == 0:
            assert np.array_equal(djxl_decode(path, tmp_path), np.rot90(img, 1)), cid
    return paths


def unique_stored(probe) -> int:
    return len({m.data["capture_id"] for m in probe.of_type("fgc.image.stored.v1")})


@pytest.mark.timeout(120)
def test_two_workers_share_the_frames_without_forking_or_losing_any(broker, probe, rig_config, stack, tmp_path):
    spool_dir = tmp_path / "run" / "spool"
    workers = {}
    for inst in ("w1", "w2"):
        cfg = rig_config(f"{inst}.toml", encoder_worker={**FAST, "instance": inst, "effort": 3})
        workers[inst] = start_worker(stack, cfg, probe, name=f"encoder_{inst}", instance=inst)
    frames = produce(probe, spool_dir, 40, shape=(240, 320))
    probe.wait_for(lambda _: unique_stored(probe) >= 40, timeout=60, what="40 captures stored")
    check_all_stored(probe, frames, tmp_path, sample_every=5)
    by_worker = collections.Counter(m.data["worker"] for m in probe.of_type("fgc.image.stored.v1"))
    assert set(by_worker) == {"w1", "w2"}, f"one worker did all the work: {by_worker}"
    assert sum(by_worker.values()) == 40, f"a capture was announced twice: {by_worker}"
    assert not list(spool_dir.glob("*.frame"))
    assert not probe.of_type("fgc.error.v1")


@pytest.mark.timeout(120)
def test_sigkill_mid_run_then_restart_loses_no_capture(broker, probe, rig_config, stack, tmp_path):
    spool_dir = tmp_path / "run" / "spool"
    # effort 7 on bigger frames: slow enough that the kill lands with work queued and one encode in flight
    cfg = rig_config(encoder_worker={**FAST, "instance": "k1", "effort": 7})
    s = start_worker(stack, cfg, probe, instance="k1")
    frames = produce(probe, spool_dir, 24, shape=(480, 640))
    probe.wait_for(lambda _: unique_stored(probe) >= 3, timeout=60, what="the first captures stored")
    s.kill("encoder_worker")
    before = unique_stored(probe)
    assert before < 24, "the worker finished before it could be killed; make the frames bigger"
    frames.update(produce(probe, spool_dir, 8, start=24, shape=(480, 640)))  # arrive while it is dead
    s.start("encoder_worker")  # same instance id: the persistent session resumes
    probe.wait_for(lambda _: unique_stored(probe) >= 32, timeout=90, what="all 32 captures stored")
    check_all_stored(probe, frames, tmp_path, sample_every=4)
    assert not list(spool_dir.glob("*.frame"))
    log = s.log("encoder_worker")
    assert log.count("==== start #") == 2


@pytest.mark.timeout(120)
def test_a_dead_siblings_frames_are_taken_over(broker, probe, rig_config, stack, tmp_path):
    """w1 dies for good; frames the broker keeps routing to its session are found by w2's spool scan."""
    spool_dir = tmp_path / "run" / "spool"
    workers = {}
    for inst in ("w1", "w2"):
        cfg = rig_config(f"{inst}.toml", encoder_worker={**FAST, "instance": inst})
        workers[inst] = start_worker(stack, cfg, probe, name=f"encoder_{inst}", instance=inst)
    workers["w1"].kill("encoder_w1")
    frames = produce(probe, spool_dir, 16)
    probe.wait_for(lambda _: unique_stored(probe) >= 16, timeout=60, what="16 captures stored by w2")
    check_all_stored(probe, frames, tmp_path)
    assert {m.data["worker"] for m in probe.of_type("fgc.image.stored.v1")} == {"w2"}
