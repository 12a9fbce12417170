"""Retention's shell with a real SQLite store, real files and the FakeBus: a file it cannot delete is named,
marked and passed over (never a crash at the next start), the hourly cap holds across restarts, a floor the
allowed deletions cannot meet is an error instead of a wipe, and the catalog forgets deleted files."""

from __future__ import annotations

import json
import sqlite3
import subprocess
from pathlib import Path

import pytest

from fgc_common.registry import ErrorCode, EventType
from fgc_testing.fakebus import FakeBroker, FakeBus
from recorder.classify import Received
from recorder.config import RecorderSettings
from recorder.service import Recorder, bus_options
from tests.harness.fakes import Clock, service_config

from .test_reconcile import sidecar

T = EventType
DAY = 86_400_000
MINUTE = 60_000
NOW = 1_800_000_000_000


def immutable(path: Path, on: bool = True) -> None:
    """chattr +i: not even root may unlink it (ext4, xfs, tmpfs here); the test fails where it cannot."""
    subprocess.run(["chattr", "+i" if on else "-i", str(path)], check=True, capture_output=True)


class Shelf:
    """One recorder's store and retention, driven step by step; `now` is the wall clock it is given."""

    def __init__(self, broker: FakeBroker, tmp_path: Path, **retention):
        self.tmp, self.broker, self.retention_settings = tmp_path, broker, retention
        self.data = tmp_path / "data"
        self.data.mkdir(exist_ok=True)
        self.now = NOW
        self.monotonic = Clock()
        self.r: Recorder | None = None
        self.open()

    def open(self) -> Recorder:
        s = RecorderSettings(
            db_path=str(self.tmp / "events.sqlite"), output_dir=str(self.data), gap_grace_ms=0,
            synchronous="NORMAL", retention=self.retention_settings,
        )  # fmt: skip
        r = Recorder(
            service_config("recorder", s), clock=lambda: self.now,
            bus=FakeBus(self.broker, "rig1", "recorder", options=bus_options(s)),
        )  # fmt: skip
        r.retention.monotonic = self.monotonic
        r.bus.start()
        r.store.open()
        self.r = r
        return r

    def restart(self) -> Recorder:
        """What the recorder's start() does with the store, in a new instance (a new process's memory)."""
        assert self.r is not None
        self.r.store.close()
        self.r.bus.stop()
        r = self.open()
        r.retention.start(self.now)
        return r

    def close(self) -> None:
        if self.r is not None:
            self.r.store.close()
            self.r.bus.stop()

    def image(self, cid: str, unix_ms: int, label: str = "cam0") -> Path:
        """A catalogued image: files on disk and its CamEvent stored (as reconciliation hands it over)."""
        env = sidecar(self.data, cid, label, unix_ms, cid.encode())
        received = Received(f"fgc/rig1/image/{label}/stored", json.dumps(env).encode(), False, self.now, True)
        self.r._flush_until_done([(None, received)])
        return self.data / label / f"{unix_ms}.jxl"

    def step(self) -> int:
        return self.r.retention.step_images(self.now)

    def states(self) -> dict[str, str]:
        return dict(self.r.store.conn.execute("SELECT capture_id, state FROM files"))

    def deletion_events(self) -> list[str]:
        rows = self.r.store.conn.execute(
            "SELECT capture_id FROM events WHERE type = ? ORDER BY pos", (T.RETENTION_DELETED,)
        )
        return [cid for (cid,) in rows]

    def errors(self, code: str) -> list[str]:
        return [m.data["message"] for m in self.broker.sent_by("recorder", T.ERROR) if m.data["code"] == code]


@pytest.fixture
def shelf(fake_broker, tmp_path):
    made: list[Shelf] = []

    def make(**retention) -> Shelf:
        s = Shelf(fake_broker, tmp_path, **retention)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def test_an_undeletable_image_is_named_marked_and_passed_over_and_retried_at_each_start(shelf):
    s = shelf(image_max_age_days=1)
    stuck = s.image("old0", NOW - 3 * DAY)
    s.image("old1", NOW - 2 * DAY)
    s.image("new", NOW)
    immutable(stuck)
    try:
        assert s.step() == 1  # old1 deleted; old0 could not be
        assert s.states() == {"old0": "undeletable", "old1": "deleted", "new": "present"}
        assert s.deletion_events() == ["old1"]  # no event claims old0 is gone
        first = s.errors(ErrorCode.RETENTION_DELETE_FAILED)
        assert len(first) == 1 and str(stuck) in first[0] and "Operation not permitted" in first[0]
        assert stuck.exists() and stuck.with_suffix(".json").exists()  # nothing of it went
        assert s.step() == 0 and len(s.errors(ErrorCode.RETENTION_DELETE_FAILED)) == 1  # passed over, not retried
        s.restart()  # the next start tries it again, says so again, and goes on
        assert len(s.errors(ErrorCode.RETENTION_DELETE_FAILED)) == 2 and s.states()["old0"] == "undeletable"
        s.image("later", NOW + 1000)  # storing goes on
        assert s.states()["later"] == "present"
    finally:
        immutable(stuck, on=False)
    s.restart()  # the cause removed: the next start deletes it, with its event
    assert s.states()["old0"] == "deleted" and s.deletion_events() == ["old1", "old0"]
    assert not stuck.exists()


def test_a_deletion_a_crash_interrupted_is_finished_at_start_with_its_event(shelf):
    s = shelf(image_max_age_days=1)
    jxl = s.image("old", NOW - 3 * DAY)
    s.image("new", NOW)
    # a crash after the row was marked and the files unlinked, before the event was stored
    s.r.store.conn.execute("UPDATE files SET state = 'deleting', deleted_ms = ?, reason = 'max_age'", (NOW,))
    for p in jxl.parent.glob(f"{jxl.stem}.*"):
        p.unlink()
    s.restart()
    assert s.states() == {"old": "deleted", "new": "deleted"}  # the test marked both: both finished
    assert sorted(s.deletion_events()) == ["new", "old"]
    assert s.errors(ErrorCode.RETENTION_DELETE_FAILED) == []


def test_the_hourly_cap_holds_across_steps_and_restarts(shelf):
    s = shelf(image_max_age_days=1, max_deletions_per_hour=4)
    for i in range(10):
        s.image(f"c{i}", NOW - (20 - i) * DAY)
    s.image("new", NOW)
    assert s.step() == 4
    assert s.step() == 0  # due, but the hour's budget is spent
    s.restart()  # a new process: the budget is seeded from what the catalog deleted in the last hour
    assert s.step() == 0
    s.monotonic.advance(61 * 60)
    assert s.step() == 4
    assert [c for c, st in s.states().items() if st == "deleted"] == [f"c{i}" for i in range(8)]


def test_a_forward_clock_step_deletes_only_what_was_old_before_it(shelf):
    s = shelf(image_max_age_days=7)
    for i, age in enumerate((10, 8, 5, 2, 0)):
        s.image(f"c{i}", NOW - age * DAY)
    s.now = NOW + 365 * DAY  # the clock jumps a year ahead
    assert s.step() == 2
    assert [c for c, st in s.states().items() if st == "present"] == ["c2", "c3", "c4"]


def test_a_floor_the_allowed_deletions_cannot_meet_is_an_error_not_a_wipe(shelf):
    s = shelf(min_free_bytes=10**6, floor_keeps_newest_min=60)
    s.r.retention.free = lambda _path: 0  # a disk something else keeps full
    for cid, age in (("h3", 180), ("h2", 120), ("m10", 10), ("m1", 1)):
        s.image(cid, NOW - age * MINUTE)
    assert s.step() == 2
    assert s.states() == {"h3": "deleted", "h2": "deleted", "m10": "present", "m1": "present"}
    full = s.errors(ErrorCode.OUTPUT_DISK_FULL)
    assert len(full) == 1 and "only the newest 60 minutes of captures are left" in full[0]
    assert s.step() == 0 and len(s.errors(ErrorCode.OUTPUT_DISK_FULL)) == 1  # once an episode


def test_the_floor_stopped_by_the_hourly_cap_says_so(shelf):
    s = shelf(min_free_bytes=10**6, floor_keeps_newest_min=0, max_deletions_per_hour=3)
    s.r.retention.free = lambda _path: 0
    for i in range(6):
        s.image(f"c{i}", NOW - (10 - i) * MINUTE)
    assert s.step() == 3
    full = s.errors(ErrorCode.OUTPUT_DISK_FULL)
    assert len(full) == 1 and "the cap of 3 deletions an hour is reached" in full[0]


def test_the_may_delete_seam_keeps_what_it_refuses(shelf):
    s = shelf(image_max_age_days=1)
    for i in range(4):
        s.image(f"c{i}", NOW - (10 - i) * DAY)
    s.image("new", NOW)
    s.r.retention.may_delete = lambda c: c.capture_id in {"c1", "c3"}  # e.g. confirmed off the rig
    assert s.step() == 2
    assert s.states() == {"c0": "present", "c1": "deleted", "c2": "present", "c3": "deleted", "new": "present"}


def test_the_catalog_forgets_a_deleted_file_after_its_days(shelf):
    """The soak's growing file (docs/faults.md): `deleted_files_keep_days` was read by nothing, so the
    catalog kept a row for every image retention ever deleted."""
    s = shelf(image_max_age_days=1, deleted_files_keep_days=2)
    for i in range(3):
        s.image(f"c{i}", NOW - (5 - i) * DAY)
    s.image("new", NOW)
    assert s.step() == 3
    s.now = NOW + 1 * DAY
    s.r.retention.step_events(s.now)
    assert len(s.states()) == 4  # remembered for 2 days
    s.now = NOW + 2 * DAY + 1
    s.r.retention.step_events(s.now)
    assert s.states() == {"new": "present"}
    # on its partial index: with nothing due yet, a step reads no deleted row
    for i in range(2000):
        s.r.store.conn.execute(
            "INSERT INTO files VALUES (?, 'cam1', ?, ?, 1, NULL, ?, 0, 'deleted', ?, 'max_age')",
            (f"cam1/{i}.jxl", f"x{i}", i, f"e{i}", s.now),
        )
    steps = []
    s.r.store.conn.set_progress_handler(lambda: steps.append(1), 100)
    assert s.r.retention.step_events(s.now) == 0
    s.r.store.conn.set_progress_handler(None, 100)
    assert len(steps) < 20, f"{len(steps) * 100} VM steps for a prune with nothing due"


def test_verify_and_reconcile_still_know_an_undeletable_file(shelf, tmp_path):
    from recorder.reconcile import Reconciler
    from recorder.verify import verify

    s = shelf(image_max_age_days=1)
    stuck = s.image("old", NOW - 3 * DAY)
    s.image("new", NOW)
    immutable(stuck)
    try:
        s.step()
    finally:
        immutable(stuck, on=False)
    assert s.states()["old"] == "undeletable"
    conn = sqlite3.connect(f"file:{tmp_path / 'events.sqlite'}?mode=ro", uri=True)
    assert {f.path: f.problem for f in verify(conn, s.data)} == {
        f"cam0/{NOW - 3 * DAY}.jxl": "ok",
        f"cam0/{NOW}.jxl": "ok",
    }
    conn.close()
    rec = Reconciler(s.data, tmp_path / "events.sqlite", "rig1", lambda _r: None, lambda: NOW)
    rec.load_known()
    assert rec.known["cam0"] == {str(NOW - 3 * DAY), str(NOW)}  # its sidecar is not read again
