"""The uplink's shell on the FakeBus with in-memory links: store rows in -> batches and objects out, the
exact events published, in order; link failures, pause/resume, expired requests, unsent images."""

from __future__ import annotations

import json

import pytest

from fgc_common.envelope import make_envelope
from fgc_common.registry import ErrorCode, EventType
from fgc_testing.fakebus import FakeBus
from tests.harness.fakes import Clock, client, service_config
from uplink.config import UplinkSettings
from uplink.service import Uplink

from .fakes import RigStore, SitePg, SiteS3

T = EventType


@pytest.fixture
def rig(tmp_path, fake_broker):
    store = RigStore(tmp_path)
    pg, s3, clock = SitePg(), SiteS3(), Clock()
    settings = UplinkSettings(state_path=str(tmp_path / "uplink.sqlite"), batch_max=3, retry_initial_s=1.0,
                              retry_max_s=4.0, status_s=1.0, upload_concurrency=1)  # fmt: skip
    up = Uplink(
        service_config("uplink", settings),
        bus=FakeBus(fake_broker, "rig1", "uplink"),
        pg=pg,
        s3=s3,
        clock=clock,
        sleep=clock.advance,
        threaded=False,
        store_path=str(store.db),
        output_dir=str(store.data),
    )
    up.start()
    yield store, up, pg, s3, clock
    up.stop()


def drain(up: Uplink) -> int:
    n = 0
    while up.step_events() or up.step_images():
        n += 1
        assert n < 1000
    return n


def test_events_go_in_store_order_lane_by_lane_the_events_lane_first(rig):
    store, up, pg, _, _ = rig
    store.telemetry(4)
    err = {"service": "x", "code": "handler.exception", "message": "m"}
    for _ in range(4):
        store.add(T.ERROR, err)
    drain(up)
    assert pg.batches == [("events", [5, 6, 7]), ("events", [8]), ("telemetry", [1, 2, 3]), ("telemetry", [4])]
    assert up.cursors == {"events": 8, "telemetry": 4}
    assert up.shipped["events"] == 8 and up.shipped["duplicates"] == 0


def test_a_cut_link_is_one_error_and_a_backoff_and_nothing_is_lost(rig, fake_broker):
    store, up, pg, _, clock = rig
    store.add(T.ERROR, {"service": "x", "code": "handler.exception", "message": "m"})
    pg.down = True
    assert not up.step_events()
    assert up.links["postgres"].state.value == "down"
    clock.advance(0.5)
    assert not up.step_events()  # still in its backoff: no attempt
    clock.advance(1.0)
    assert not up.step_events()  # tried again, failed again: the backoff doubles
    errors = [m.data for m in fake_broker.sent_by("uplink", T.ERROR)]
    assert [e["code"] for e in errors] == [ErrorCode.UPLINK_LINK_DOWN]  # one error a outage
    pg.down = False
    clock.advance(2.0)
    drain(up)
    assert len(pg.events) == 1
    states = [m.data["links"]["postgres"] for m in fake_broker.sent_by("uplink", T.UPLINK_STATE)]
    assert "down" in states and states[-1] == "up"


def test_after_a_restart_the_site_s_cursor_wins_and_copies_are_dropped(rig):
    store, up, pg, _, _ = rig
    for _ in range(5):
        store.add(T.ERROR, {"service": "x", "code": "handler.exception", "message": "m"})
    drain(up)
    pg.progress["events"] = 2  # a commit answer lost: the site's cursor is behind what was sent
    up.links["postgres"].failed("cut", 0.0)
    up.links["postgres"].retry_at = 0.0
    drain(up)
    assert len(pg.events) == 5 and up.shipped["duplicates"] == 3


def test_images_thumbnails_first_each_confirmed_object_one_event(rig, fake_broker):
    store, up, _, s3, _ = rig
    a, b = store.image(1), store.image(2, thumb=False)
    drain(up)
    assert s3.puts == [
        "rig1/cam0/1765593940001.thumb.jpg",
        "rig1/cam0/1765593940001.jxl",
        "rig1/cam0/1765593940001.json",
        "rig1/cam0/1765593940002.jxl",
        "rig1/cam0/1765593940002.json",
    ]
    uploaded = [m.data for m in fake_broker.sent_by("uplink", T.UPLINK_UPLOADED)]
    assert [(u["stored_event_id"], u["part"]) for u in uploaded] == [
        (a["id"], "thumb"), (a["id"], "jxl"), (a["id"], "sidecar"), (b["id"], "jxl"), (b["id"], "sidecar")
    ]  # fmt: skip
    assert uploaded[1]["sha256"] == a["data"]["sha256"]


def test_bytes_changed_on_disk_are_refused_by_their_checksum_and_reported(rig, fake_broker):
    store, up, _, s3, _ = rig
    env = store.image(1, thumb=False)
    (store.data / "cam0" / "1765593940001.jxl").write_bytes(b"tampered")
    drain(up)
    assert "rig1/cam0/1765593940001.jxl" not in s3.objects
    codes = [m.data["code"] for m in fake_broker.sent_by("uplink", T.ERROR)]
    assert codes == [ErrorCode.UPLINK_BAD_DIGEST]
    assert env["id"] in json.dumps([m.data for m in fake_broker.sent_by("uplink", T.UPLINK_UPLOADED)])  # sidecar


def test_another_object_under_the_key_is_a_conflict_never_overwritten(rig, fake_broker):
    store, up, _, s3, _ = rig
    store.image(1, thumb=False)
    s3.objects["rig1/cam0/1765593940001.jxl"] = (b"other", "00" * 32)
    drain(up)
    assert s3.objects["rig1/cam0/1765593940001.jxl"] == (b"other", "00" * 32)
    assert [m.data["code"] for m in fake_broker.sent_by("uplink", T.ERROR)] == [ErrorCode.UPLINK_OBJECT_CONFLICT]


def control(fake_broker, data: dict, time_ms: int | None = None) -> None:
    env = make_envelope("fgc/rig1/operator", T.CONTROL_SET, data, 1, time_ms=time_ms)
    fake_broker.inject("fgc/rig1/control/set", json.dumps(env))


def test_pause_and_resume_from_the_control_topic_answered_by_the_uplink(rig, fake_broker):
    store, up, pg, _, _ = rig
    op = client(fake_broker, "operator")
    control(fake_broker, {"uplink_active": False, "correlation_id": "p1"})
    store.add(T.ERROR, {"service": "x", "code": "handler.exception", "message": "m"})
    assert not up.step_events() and not pg.events
    control(fake_broker, {"uplink_active": True, "correlation_id": "p2"})
    drain(up)
    assert len(pg.events) == 1
    results = [m.data for m in fake_broker.sent_by("uplink", T.CONTROL_RESULT)]
    assert [(r["correlation_id"], r["accepted"]) for r in results] == [("p1", True), ("p2", True)]
    control(fake_broker, {"active": False, "correlation_id": "s1"})  # the scheduler's: no answer from us
    assert len(fake_broker.sent_by("uplink", T.CONTROL_RESULT)) == 2
    op.stop()


def test_a_request_that_arrives_after_its_expiry_is_refused_not_run(rig, fake_broker):
    _, up, _, _, _ = rig
    control(fake_broker, {"uplink_active": False, "correlation_id": "late"}, time_ms=up.wall_ms() - 120_000)
    assert not up.paused
    results = [m.data for m in fake_broker.sent_by("uplink", T.CONTROL_RESULT)]
    assert results[-1]["accepted"] is False and "expired" in results[-1]["reason"]
    assert ErrorCode.INPUT_EXPIRED in [m.data["code"] for m in fake_broker.sent_by("uplink", T.ERROR)]


def test_an_image_retention_deleted_before_upload_is_an_unsent_event(rig, fake_broker):
    store, up, _, s3, _ = rig
    env = store.image(1)
    with store.store.transaction() as conn:
        conn.execute("UPDATE files SET state = 'deleted', reason = 'min_free' WHERE event_id = ?", (env["id"],))
    s3.down = True
    drain(up)
    unsent = [m.data for m in fake_broker.sent_by("uplink", T.UPLINK_UNSENT)]
    want = {"stored_event_id": env["id"], "capture_id": "c1", "label": "cam0", "path": "cam0/1765593940001.jxl"}
    assert unsent == [{**want, "parts": ["thumb", "jxl", "sidecar"], "reason": "min_free"}]
    drain(up)
    assert len(fake_broker.sent_by("uplink", T.UPLINK_UNSENT)) == 1  # once


def test_the_lag_and_the_links_are_on_metrics_too(tmp_path, fake_broker):
    import httpx

    from tests.harness.broker import free_port

    store = RigStore(tmp_path)
    store.add(T.ERROR, {"service": "x", "code": "handler.exception", "message": "m"})
    store.image(1)
    port = free_port()
    settings = UplinkSettings(state_path=str(tmp_path / "uplink.sqlite"), metrics_port=port)
    up = Uplink(service_config("uplink", settings), bus=FakeBus(fake_broker, "rig1", "uplink"), pg=SitePg(),
                s3=SiteS3(), threaded=False, store_path=str(store.db), output_dir=str(store.data))  # fmt: skip
    up.start()
    try:
        text = httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=10).text
        assert 'fgc_uplink_lag_events{lane="events"} 2.0' in text  # the error and the CamEvent
        assert "fgc_uplink_lag_images 1.0" in text
        assert 'fgc_uplink_link_state{link="postgres",state="connecting"} 1.0' in text
        drain(up)
        up.publish_state(force=True)
        text = httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=10).text
        assert 'fgc_uplink_lag_events{lane="events"} 0.0' in text and "fgc_uplink_lag_images 0.0" in text
        assert 'fgc_uplink_link_state{link="s3",state="up"} 1.0' in text
    finally:
        up.stop()


def test_a_caught_up_uplink_announces_its_state_once_a_minute_not_after_each_of_its_own(rig, fake_broker):
    store, up, _, _, clock = rig
    drain(up)
    up.publish_state(force=True)
    states = lambda: fake_broker.sent_by("uplink", T.UPLINK_STATE)  # noqa: E731
    n = len(states())
    last = states()[-1].data
    for _ in range(5):  # the recorder stores each state event; the uplink ships it: a new cursor each time
        store.add(T.UPLINK_STATE, last, "uplink")
        clock.advance(1.5)
        drain(up)
        up.publish_state()
    assert len(states()) == n  # caught up: no state event about its own state events
    clock.advance(60.0)
    up.publish_state()
    assert len(states()) == n + 1 and states()[-1].data["cursors"]["events"] == 5
    store.image(1)  # a backlog again: announced at once
    clock.advance(1.5)
    up.publish_state()
    assert len(states()) == n + 2 and states()[-1].data["lag"]["images"] == 1


def test_a_backlog_longer_than_both_lookaheads_is_uploaded_whole(rig, monkeypatch):
    """The thumbnail pass (newest first) and the backlog pass (oldest first) each read the images they
    have work for: once the newest had their thumbnails and the oldest their .jxl and sidecar, reading
    the same lists for both found nothing to do and the backlog stalled (seen in make fleet-faults)."""
    import uplink.service as service

    store, up, _, s3, _ = rig
    monkeypatch.setattr(service, "IMAGES_LOOKAHEAD", 3)
    for n in range(10):  # more than two lookaheads
        store.image(n)
    drain(up)
    want = {f"rig1/cam0/{1765593940000 + n}{suffix}" for n in range(10) for suffix in (".jxl", ".json", ".thumb.jpg")}
    assert set(s3.objects) == want
    newest_thumbs = [k for k in s3.puts if k.endswith(".thumb.jpg")][:3]
    assert newest_thumbs == [f"rig1/cam0/{1765593940000 + n}.thumb.jpg" for n in (9, 8, 7)]  # newest first


def test_with_several_puts_in_flight_every_object_goes_once_thumbnails_first(tmp_path, fake_broker):
    store = RigStore(tmp_path)
    s3 = SiteS3()
    settings = UplinkSettings(state_path=str(tmp_path / "uplink.sqlite"), upload_concurrency=4)
    up = Uplink(service_config("uplink", settings), bus=FakeBus(fake_broker, "rig1", "uplink"), pg=SitePg(),
                s3=s3, threaded=False, store_path=str(store.db), output_dir=str(store.data))  # fmt: skip
    up.start()
    try:
        for n in range(10):
            store.image(n)
        steps = 0
        while up.step_images():
            steps += 1
            assert steps < 1000
    finally:
        up.stop()
    want = {f"rig1/cam0/{1765593940000 + n}{suffix}" for n in range(10) for suffix in (".jxl", ".json", ".thumb.jpg")}
    assert set(s3.objects) == want
    assert sorted(s3.puts) == sorted(want)  # none PUT twice
    assert all(k.endswith(".thumb.jpg") for k in s3.puts[:6])  # the thumbnails went ahead (4 in flight at most)
    assert up.shipped["objects"] == 30 and not up._inflight
