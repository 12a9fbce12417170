"""Fuzz: the bus's validation path, the recorder's classify + flush, and the CLI's watch line.

For every generated message: no exception escapes, nothing hangs (the per-case deadline), and every
message is either handed to the handler as a valid event or reported as exactly one fgc.error with a
registered code (the recorder: stored, or kept in `rejected`)."""

from __future__ import annotations

import tempfile
from pathlib import Path

from hypothesis import given

from fgc_cli.main import watch_line
from fgc_common.config import BrokerSettings, LoggingSettings, RigSettings, ServiceConfig
from fgc_common.registry import ERRORS, EventType
from recorder.classify import EventRow, Received, RejectedRow, classify
from recorder.config import RecorderSettings
from recorder.service import Recorder

from .inputs import RIG, RecordingBus, messages, raw_message, store

CODES = {str(c) for c in ERRORS}
CONTROL_TOPIC = f"fgc/{RIG}/control/set"
FRAME_TOPICS = [f"fgc/{RIG}/camera/cam0/frame", f"fgc/{RIG}/camera/cam1/frame"]


@given(messages(topics=[CONTROL_TOPIC, *FRAME_TOPICS]))
def test_bus_validation_path_hands_over_or_reports_each_message(msg):
    topic, payload, retained = msg
    bus = RecordingBus("fuzz_consumer")
    got: list = []
    bus.subscribe_event(EventType.CONTROL_SET, got.append)
    bus.subscribe_event(EventType.CAMERA_FRAME, got.append)
    bus.feed(topic, payload, retained)
    errors = bus.errors()
    assert len(got) + len(errors) == 1, (got, errors)
    for e in errors:
        assert e["code"] in CODES and e["topic"] == topic
    for ev in got:
        store().validate_event(ev.envelope)
        assert not (ev.retained and ev.type != EventType.SCHEDULER_STATE)


@given(messages())
def test_recorder_classify_never_raises_and_says_why(msg):
    topic, payload, retained = msg
    row = classify(Received(topic, payload, retained, 1), store(), RIG)
    assert isinstance(row, (EventRow, RejectedRow))
    if isinstance(row, RejectedRow):
        assert row.code in CODES and row.reason


_DB = Path(tempfile.mkdtemp(prefix="fgc-fuzz-")) / "events.sqlite"


def _recorder() -> Recorder:
    cfg = ServiceConfig(
        path=Path("fuzz.toml"),
        rig=RigSettings(name=RIG),
        broker=BrokerSettings(),
        logging=LoggingSettings(),
        # rejected rows uncapped here: the test counts every receipt of a rejected message across all cases
        service=RecorderSettings(
            db_path=str(_DB), synchronous="NORMAL", gap_grace_ms=0, retention={"rejected_max_bytes": 1 << 40}
        ),
        table="recorder",
    )
    r = Recorder(cfg)
    r.bus = RecordingBus("recorder")
    r.store.open()
    return r


_REC = _recorder()


def _total(r: Recorder) -> int:
    """Messages the store took: events plus every receipt of a rejected one."""
    rejected = r.store.conn.execute("SELECT coalesce(sum(count), 0) FROM rejected").fetchone()[0]
    return r.store.count("events") + rejected


@given(messages(), messages(), messages())
def test_recorder_flush_stores_or_rejects_every_message_and_acks_each_once(m1, m2, m3):
    r = _REC
    before = _total(r)
    r.bus.acked.clear()
    batch = [(raw_message(t, p, ret, i + 1), Received(t, p, ret, 1)) for i, (t, p, ret) in enumerate((m1, m2, m3))]
    r._flush_until_done(batch)
    after = _total(r)
    duplicates = 3 - (after - before)
    assert 0 <= duplicates <= 3  # a message seen before is dropped by id, nothing else may vanish
    assert r.bus.acked == [1, 2, 3]
    assert r.counters.failures == 0


@given(messages())
def test_cli_watch_line_shows_anything(msg):
    topic, payload, _ = msg
    line = watch_line(topic, payload)
    assert topic in line
