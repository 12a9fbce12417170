"""The database file stays flat while its rows are: the soak's stream (a capture a second, four cameras, retention
in balance) on a simulated clock, and a write-ahead log that readers made grow is cut back.

The soak's open caveat (docs/faults.md) was this: the file grew ~330 bytes for every image retention deleted,
the catalog's row of a deleted file (and its two index entries), because `deleted_files_keep_days` was a
setting nothing read."""

from __future__ import annotations

import json
import sqlite3
import uuid
from pathlib import Path

from fgc_common.envelope import make_envelope
from fgc_testing.fakebus import FakeBus
from recorder.classify import Received
from recorder.config import RecorderSettings
from recorder.service import Recorder, bus_options
from tests.harness.fakes import service_config

EXAMPLES = Path(__file__).parents[2] / "schemas" / "examples"
CAMERAS = 4
MINUTE = 60_000


def example(event_type: str) -> dict:
    return json.loads(sorted((EXAMPLES / event_type).glob("valid*.json"))[0].read_text())["data"]


class SoakStream:
    """What the soak's rig records each capture (motor, scheduler, trigger, frames, CamEvents, telemetry),
    fed to a recorder's store on a clock the test moves, with retention's steps between batches."""

    def __init__(self, fake_broker, tmp_path: Path, keep_min: float = 1.0, **settings):
        days = keep_min / 1440
        kinds = ("fgc.motor.cmd.v1", "fgc.scheduler.state.v1", "fgc.camera.trigger.v1", "fgc.camera.frame.v1",
                 "fgc.image.stored.v1", "fgc.motor.telemetry.v1", "fgc.retention.deleted.v1")  # fmt: skip
        retention = {
            "image_max_age_days": days, "events_keep_days": dict.fromkeys(kinds, days),
            "deleted_files_keep_days": days, "check_s": 5.0, **settings.pop("retention", {}),
        }  # fmt: skip
        s = RecorderSettings(
            db_path=str(tmp_path / "events.sqlite"), output_dir=str(tmp_path / "data"), gap_grace_ms=0,
            synchronous="NORMAL", retention=retention, **settings,
        )  # fmt: skip
        (tmp_path / "data").mkdir(exist_ok=True)
        self.now = 1_800_000_000_000
        self.r = Recorder(
            service_config("recorder", s), clock=lambda: self.now,
            bus=FakeBus(fake_broker, "rig1", "recorder", options=bus_options(s)),
        )  # fmt: skip
        self.r.bus.start()
        self.r.store.open()
        self.db = Path(s.db_path)
        self.seq: dict[str, int] = {}
        self.data = {t: example(t) for t in kinds[:-1]}
        self.next_step = self.now

    def _env(self, source: str, event_type: str, data: dict) -> bytes:
        self.seq[source] = self.seq.get(source, 0) + 1
        env = make_envelope(f"fgc/rig1/{source}", event_type, data, self.seq[source], time_ms=self.now)
        return json.dumps(env, separators=(",", ":")).encode()

    def capture(self) -> None:
        now, cid, d = self.now, uuid.uuid4().hex[:12], self.data
        msgs = [("motor/cmd", self._env("scheduler", "fgc.motor.cmd.v1", d["fgc.motor.cmd.v1"]))]
        msgs.append(("scheduler/state", self._env("scheduler", "fgc.scheduler.state.v1", d["fgc.scheduler.state.v1"])))
        trig = {**d["fgc.camera.trigger.v1"], "capture_id": cid, "unix_ms": now}
        msgs.append(("camera/cmd/trigger", self._env("scheduler", "fgc.camera.trigger.v1", trig)))
        for i in range(CAMERAS):
            label = f"cam{i}"
            frame = {**d["fgc.camera.frame.v1"], "capture_id": cid, "label": label, "unix_ms": now}
            msgs.append((f"camera/{label}/frame", self._env("camera_service", "fgc.camera.frame.v1", frame)))
            stored = {**d["fgc.image.stored.v1"], "capture_id": cid, "label": label, "unix_ms": now,
                      "path": f"data/{label}/{now}.jxl", "thumbnail_path": f"data/{label}/{now}.thumb.jpg",
                      "sha256": "ab" * 32}  # fmt: skip
            msgs.append((f"image/{label}/stored", self._env("encoder_worker", "fgc.image.stored.v1", stored)))
        tel = d["fgc.motor.telemetry.v1"]
        msgs += [("motor/telemetry", self._env("motor_gateway", "fgc.motor.telemetry.v1", tel)) for _ in range(2)]
        self.r.flush([(None, Received(f"fgc/rig1/{t}", p, False, now)) for t, p in msgs])
        if now >= self.next_step:  # as the writer does: a step every check_s, again at once while more is due
            self.next_step = now + 5000
            while self.r.retention.step(now) != (0, 0):
                pass
        self.now += 1000

    def run(self, minutes: float) -> None:
        for _ in range(int(minutes * 60)):
            self.capture()

    def pages(self) -> int:
        """The main file's size in pages (in use and free)."""
        return self.r.store.conn.execute("PRAGMA page_count").fetchone()[0]

    def rows(self) -> dict[str, int]:
        c = self.r.store.conn
        return {t: c.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in ("events", "files")}

    def close(self) -> None:
        self.r.store.close()
        self.r.bus.stop()


def test_the_file_stops_growing_once_retention_is_in_balance(fake_broker, tmp_path):
    s = SoakStream(fake_broker, tmp_path, keep_min=1.0)
    try:
        s.run(2.5)  # past the first minute's fill: retention deletes as much as comes in
        rows, pages = s.rows(), s.pages()
        s.run(3)
        later_rows, later_pages = s.rows(), s.pages()
        table_bytes = dict(s.r.store.conn.execute("SELECT name, sum(pgsize) FROM dbstat GROUP BY name"))
    finally:
        s.close()
    for table in rows:  # the rows are flat ...
        assert abs(later_rows[table] - rows[table]) <= 0.05 * rows[table] + 10, (table, rows, later_rows)
    # ... and so is the file: before, a catalog row for every deleted image, 4 a second (~50 pages here)
    assert later_pages <= pages * 1.02 + 4, f"{pages} -> {later_pages} pages; by table {table_bytes}"


def test_a_wal_readers_made_grow_is_cut_back_at_the_next_retention_check(fake_broker, tmp_path):
    s = SoakStream(fake_broker, tmp_path, keep_min=60.0, wal_max_bytes=1024 * 1024)
    wal = s.db.with_name(s.db.name + "-wal")
    reader = sqlite3.connect(f"file:{s.db}?mode=ro", uri=True, isolation_level=None)
    try:
        s.run(0.5)
        reader.execute("BEGIN")  # a reader that keeps its snapshot (a slow dashboard page, a long export)
        reader.execute("SELECT count(*) FROM events").fetchone()
        s.run(2)  # the automatic checkpoints cannot get past the reader: the WAL grows
        grown = wal.stat().st_size
        assert grown > 3 * 1024 * 1024
        assert s.r.store.checkpoint() is False  # still held: it gives up at once and tries again later
        reader.execute("COMMIT")
        s.r.retention.step(s.now)  # the next retention check: checkpointed and truncated
        assert wal.stat().st_size <= 1024 * 1024, f"WAL {wal.stat().st_size} bytes after the check (was {grown})"
        s.run(0.5)
        assert wal.stat().st_size <= 1024 * 1024  # the automatic checkpoints keep it under the limit again
        assert s.r.store.checkpoint() is None  # and then there is nothing to do
    finally:
        reader.close()
        s.close()
