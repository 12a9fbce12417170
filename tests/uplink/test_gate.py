"""Retention with the uplink on (fgc_common.uplink_gate in the recorder's retention): by age, only images
whose every object the site confirmed; telemetry only as far as the site holds it; the floor ungated."""

from __future__ import annotations

import itertools
from pathlib import Path

from fgc_common.clock import unix_ms
from fgc_common.envelope import make_envelope
from fgc_common.registry import EventType
from fgc_common.uplink_gate import UploadGate, uplink_enabled
from recorder.retention import Retention, RetentionSettings
from recorder.retention_policy import everything_deletable

from .fakes import RigStore

T = EventType


def retention(rig: RigStore, gate: bool = True, free: int = 10**12, **settings) -> Retention:
    seq = itertools.count(1)
    return Retention(
        RetentionSettings(**settings),
        rig.store,
        rig.data,
        "rig1",
        lambda t, d: make_envelope("fgc/rig1/recorder", t, d, next(seq)),
        lambda env: None,
        lambda *a, **k: None,
        free=lambda _p: free,
        may_delete=UploadGate(rig.store._c()).may_delete if gate else everything_deletable,
        prune_upto=UploadGate(rig.store._c()).prune_limit if gate else None,
    )


def confirm(rig: RigStore, env: dict, parts) -> None:
    d = env["data"]
    for part in parts:
        rig.add(T.UPLINK_UPLOADED, {"stored_event_id": env["id"], "capture_id": d["capture_id"], "label": "cam0",
                                    "part": part, "key": f"rig1/cam0/x.{part}", "bytes": 1, "sha256": "ab" * 32},
                "uplink", d["capture_id"])  # fmt: skip


def present(rig: RigStore) -> set[str]:
    return {p for (p,) in rig.store._c().execute("SELECT path FROM files WHERE state = 'present'")}


def test_by_age_only_images_the_site_confirmed_whole(tmp_path):
    rig = RigStore(tmp_path)
    a, b, c = rig.image(1), rig.image(2), rig.image(3, thumb=False)
    confirm(rig, a, ["thumb", "jxl", "sidecar"])
    confirm(rig, b, ["jxl", "sidecar"])  # its thumbnail is not at the site yet
    confirm(rig, c, ["jxl", "sidecar"])
    newest = rig.image(3 * 86_400_000)  # ages count back from the newest capture: a, b, c are 3 days old
    r = retention(rig, image_max_age_days=1.0)
    assert r.step_images(unix_ms()) == 2
    assert present(rig) == {"cam0/1765593940002.jxl", f"cam0/{newest['data']['unix_ms']}.jxl"}
    assert not (rig.data / "cam0" / "1765593940001.jxl").exists()
    ungated = retention(rig, gate=False, image_max_age_days=1.0)
    assert ungated.step_images(unix_ms()) == 1  # without the uplink: as before


def test_the_free_space_floor_is_not_gated(tmp_path):
    rig = RigStore(tmp_path)
    rig.image(1)
    r = retention(rig, free=0, min_free_bytes=10**9, floor_keeps_newest_min=0)
    assert r.step_images(unix_ms()) == 1  # the disk comes first; the uplink reports it unsent


def test_telemetry_is_pruned_only_as_far_as_the_site_holds_it(tmp_path):
    rig = RigStore(tmp_path)
    rig.telemetry(6)  # pos 1..6, time now: due when the keep time is 0 days old... use a cutoff in the future
    state = {"site": "s", "paused": False, "links": {"postgres": "up", "s3": "up"},
             "lag": {"events": 0, "telemetry": 2, "images": 0, "bytes": 0}, "cursors": {"events": 0, "telemetry": 4},
             "shipped": {"events": 0, "duplicates": 0, "objects": 0, "bytes": 0}}  # fmt: skip
    rig.add(T.UPLINK_STATE, state, "uplink")
    r = retention(rig, events_keep_days={str(T.MOTOR_TELEMETRY): 1.0})
    future = unix_ms() + 2 * 86_400_000
    assert r.step_events(future) == 4
    left = [p for (p,) in rig.store._c().execute("SELECT pos FROM events WHERE type = ?", (str(T.MOTOR_TELEMETRY),))]
    assert left == [5, 6]


def test_the_gate_is_on_only_with_an_uplink_table(tmp_path: Path):
    with_uplink, without = tmp_path / "a.toml", tmp_path / "b.toml"
    with_uplink.write_text('[rig]\nname = "r"\n[uplink]\nsite = "s"\n')
    without.write_text('[rig]\nname = "r"\n')
    assert uplink_enabled(with_uplink) and not uplink_enabled(without) and not uplink_enabled(tmp_path / "none")
