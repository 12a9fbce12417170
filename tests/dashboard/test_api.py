"""The JSON API against a real broker, a store the real recorder wrote, and the real scheduler."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fgc_common.clock import unix_ms
from tests.dashboard.conftest import IMAGE_H, IMAGE_W, LABELS, MAX_STREAMS, N_CAPTURES
from tests.dashboard.events import Sequence
from tests.harness.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


def test_state_holds_the_recorded_cameras_and_the_live_scheduler(running):
    with running.client() as c:
        s = c.get("/api/state").json()
    assert [cam["label"] for cam in s["cameras"]] == LABELS and all(cam["online"] for cam in s["cameras"])
    assert s["scheduler"]["mode"] == "scan" and s["scheduler"]["condition"] == "paused"
    names = {v["name"]: v for v in s["services"]}
    assert names["scheduler"]["online"] and names["recorder"]["online"] and names["scheduler"]["version"]
    assert s["disk"]["free_bytes"] > 0 and s["disk"]["spool_files"] == 0


def test_health_and_metrics(running):
    seq = Sequence()
    env = seq.stored("live-1", "cam2", unix_ms(), output_dir=str(running.recorded.output_dir))
    running.probe.send_raw("fgc/rig1/image/cam2/stored", json.dumps(env))
    with running.client() as c:
        h = c.get("/healthz")
        wait_until(
            lambda: 'fgc_captures_total{camera="cam2"} 1.0' in c.get("/metrics").text, 10, "the live image counted"
        )
        m = c.get("/metrics")
    assert h.status_code == 200 and h.json()["bus"] is True and h.json()["store"] is True
    assert m.status_code == 200
    text = m.text
    assert 'fgc_service_up{service="scheduler"} 1.0' in text
    assert 'fgc_camera_online{camera="cam0"} 1.0' in text
    assert "fgc_output_disk_free_bytes" in text and "fgc_spool_bytes 0.0" in text
    assert 'fgc_encode_seconds_bucket{camera="cam2",le="0.025"} 1.0' in text  # 12.5 ms


def test_catalog_pages_cover_every_capture_once_newest_first(running):
    seen = []
    with running.client() as c:
        offset = 0
        while offset is not None:
            page = c.get("/api/captures", params={"offset": offset, "limit": 20, "camera": "cam1"}).json()
            assert page["total"] == N_CAPTURES
            seen += [i["capture_id"] for i in page["items"]]
            offset = page["next_offset"]
        assert seen == list(reversed(running.recorded.capture_ids))
        last = c.get("/api/captures", params={"offset": 40, "limit": 20, "camera": "cam1"}).json()
        assert len(last["items"]) == 5 and last["next_offset"] is None and last["prev_offset"] == 20
        beyond = c.get("/api/captures", params={"offset": 45, "limit": 20, "camera": "cam1"}).json()
        assert beyond["items"] == [] and beyond["total"] == N_CAPTURES
        exact = c.get("/api/captures", params={"offset": 0, "limit": 45, "camera": "cam1"}).json()
        assert len(exact["items"]) == 45 and exact["next_offset"] is None
        for bad in ({"limit": 0}, {"limit": 201}, {"offset": -1}, {"limit": "x"}):
            r = c.get("/api/captures", params=bad)
            assert r.status_code == 422 and r.json()["detail"], bad


def test_catalog_filters_by_camera_position_and_time(running):
    with running.client() as c:
        cam3 = c.get("/api/captures", params={"camera": "cam3", "limit": 200}).json()
        assert cam3["total"] == N_CAPTURES - 1  # capture 7 has no cam3 image
        at = c.get("/api/captures", params={"yaw": 30.0, "pitch": 20.0, "limit": 200}).json()
        assert at["total"] == 4 and all(i["yaw_deg"] == 30.0 and i["pitch_deg"] == 20.0 for i in at["items"])
        wrapped = c.get("/api/captures", params={"yaw": 390.0, "pitch": 20.0, "limit": 200}).json()
        assert wrapped["total"] == 4  # yaw is compared modulo 360
        grid = c.get("/api/captures", params={"grid_index": 3, "limit": 200}).json()
        assert {i["grid_index"] for i in grid["items"]} == {3} and grid["total"] == 5
        recent = c.get("/api/captures", params={"since": "-10m", "limit": 200}).json()
        assert 0 < recent["total"] < N_CAPTURES
        bad = c.get("/api/captures", params={"since": "yesterday-ish"})
        assert bad.status_code == 422 and "since" in bad.json()["detail"]


def test_one_capture_its_images_downloads_and_metadata(running):
    cid = running.recorded.capture_ids[-1]
    with running.client() as c:
        cap = c.get(f"/api/captures/{cid}").json()
        assert cap["complete"] and [f["label"] for f in cap["files"]] == LABELS
        f = cap["files"][0]
        png = c.get(f["urls"]["png"])
        assert png.status_code == 200 and png.headers["content-type"] == "image/png" and png.content[:4] == b"\x89PNG"
        jpeg = c.get(f["urls"]["jpeg"])
        assert jpeg.headers["content-type"] == "image/jpeg" and jpeg.content[:2] == b"\xff\xd8"
        assert c.get(f["urls"]["png"]).content == png.content  # the cache gives the same bytes
        jxl = c.get(f["urls"]["jxl"])
        assert jxl.status_code == 200 and "attachment" in jxl.headers["content-disposition"]
        assert jxl.content == Path(f["path"]).read_bytes()
        meta = c.get(f["urls"]["metadata"]).json()
        assert meta["capture_id"] == cid and meta["label"] == "cam0" and meta["path"] == f["path"]
        thumb = c.get(f["urls"]["thumbnail"])
        assert thumb.status_code == 200 and thumb.content[:2] == b"\xff\xd8"
        assert c.get(f"/api/captures/{cid}/cam9/image").status_code == 404
        assert c.get("/api/captures/no-such-capture").status_code == 404


@pytest.mark.parametrize("name", ["absolute", "dotdot", "symlink"])
def test_a_stored_path_leading_outside_the_output_dir_is_never_read(running, name):
    cid = running.recorded.forged[name]
    with running.client() as c:
        for kind in ("image", "jxl", "thumbnail", "metadata"):
            r = c.get(f"/api/captures/{cid}/cam0/{kind}")
            assert r.status_code == 404, (name, kind, r.status_code)
            assert b"JXL" not in r.content and b"\xff\x0a" not in r.content[:2]


@pytest.mark.parametrize(
    "path",
    [
        "/api/captures/..%2F..%2Fetc%2Fpasswd",
        "/api/captures/%2E%2E/cam0/jxl",
        "/api/captures/cap001/..%2F..%2Fetc/jxl",
        "/api/captures/cap001/cam0%2F..%2F../jxl",
    ],
)
def test_path_like_ids_and_labels_never_escape(running, path):
    with running.client() as c:
        r = c.get(path)
    assert r.status_code in (404, 422) and "root:" not in r.text


def test_trace_of_a_capture_lists_its_trigger_frames_and_stored_images_in_order(running):
    cid = running.recorded.capture_ids[7]  # the capture without cam3
    with running.client() as c:
        tr = c.get(f"/api/trace/{cid}").json()
        assert c.get("/api/trace/nothing-here").status_code == 404
    steps = [s["step"] for s in tr["steps"]]
    assert steps[0] == "trigger" and steps.count("frame") == 3 and steps.count("stored") == 3
    assert tr["stored_labels"] == ["cam0", "cam1", "cam2"]
    assert all(s["delta_ms"] >= 0 for s in tr["steps"]) and tr["total_ms"] == sum(s["delta_ms"] for s in tr["steps"])


def test_tail_filters(running):
    with running.client() as c:
        t = c.get("/api/tail", params={"type": "fgc.scheduler.state", "limit": 5}).json()
        assert t["entries"] and all(e["type"] == "fgc.scheduler.state.v1" for e in t["entries"])
        t = c.get("/api/tail", params={"topic": "fgc/rig1/camera/+/status"}).json()
        assert {e["topic"] for e in t["entries"]} <= {f"fgc/rig1/camera/{lb}/status" for lb in LABELS}
        assert c.get("/api/tail", params={"limit": 501}).status_code == 422


def test_controls_without_login_are_refused_and_nothing_is_sent(running):
    before = len(running.probe.of_type("fgc.control.set.v1"))
    with running.client() as c:
        assert c.post("/api/control/pause").status_code == 401
        assert c.post("/api/control/point", json={"heading": 135}).status_code == 401
        assert c.post("/api/login", json={"password": "wrong-password"}).status_code == 401
        assert c.post("/api/control/scan", headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert len(running.probe.of_type("fgc.control.set.v1")) == before


def test_a_logged_in_control_without_csrf_token_or_from_another_origin_is_refused(running):
    before = len(running.probe.of_type("fgc.control.set.v1"))
    with running.client() as c:
        csrf = running.login(c)
        assert c.post("/api/control/resume", headers={"Origin": running.url}).status_code == 403
        evil = {"Origin": "http://evil.example", "X-CSRF-Token": csrf}
        assert c.post("/api/control/resume", headers=evil).status_code == 403
        assert c.post("/api/control/resume", headers={"X-CSRF-Token": csrf}).status_code == 403  # no Origin
    assert len(running.probe.of_type("fgc.control.set.v1")) == before


def test_logged_in_controls_show_the_schedulers_answer(running):
    with running.client() as c:
        csrf = running.login(c)
        h = {"Origin": running.url, "X-CSRF-Token": csrf}
        ok = c.post("/api/control/interval", json={"seconds": 3.5}, headers=h)
        assert ok.status_code == 200 and ok.json()["accepted"] is True and ok.json()["applied"] == {"interval_s": 3.5}
        out = c.post("/api/control/point", json={"heading": 200}, headers=h)
        assert out.status_code == 200 and out.json()["accepted"] is False
        assert "yaw limits" in out.json()["reason"]  # the scheduler's own words
        assert c.post("/api/control/point", json={"heading": 360}, headers=h).status_code == 422
        assert c.post("/api/control/interval", json={"seconds": 0}, headers=h).status_code == 422
        token = c.post("/api/control/scan", headers={"Authorization": f"Bearer {running.password}"})
        assert token.status_code == 200 and token.json()["accepted"] is True
    sets = running.probe.of_type("fgc.control.set.v1")
    assert sets and all(m.json["source"] == "fgc/rig1/dashboard" for m in sets)
    wait_until(lambda: running.dash.snapshot()["scheduler"]["interval_s"] == 3.5, 10, "the interval applied")


def test_the_html_pages_render_from_the_same_sources(running):
    cid = running.recorded.capture_ids[-1]
    with running.client() as c:
        listing = c.get("/captures", params={"camera": "cam2"})
        assert listing.status_code == 200 and 'id="capture-list"' in listing.text, listing.text[-2000:]
        total = c.get("/api/captures", params={"camera": "cam2"}).json()["total"]
        assert f"/captures/{cid}" in listing.text and f"{total} captures, 1–20" in listing.text
        older = c.get("/captures", params={"camera": "cam2", "offset": 40})
        assert 'id="newer"' in older.text and 'id="older"' not in older.text
        bad = c.get("/captures", params={"since": "soon", "grid_index": "123456789012"})
        assert bad.status_code == 200 and 'class="error"' in bad.text
        page = c.get(f"/captures/{cid}")
        assert page.status_code == 200 and page.text.count('class="image"') == 4
        assert c.get("/captures/unknown-capture").status_code == 404
        assert c.get(f"/trace/{cid}").status_code == 200 and c.get("/trace/unknown").status_code == 404
        for path in ("/", "/coverage", "/coverage?fragment=1", "/tail", "/controls", "/login"):
            assert c.get(path).status_code == 200, path
        assert "<script>" not in c.get("/login", params={"next": "<script>"}).text.split("</head>")[1]


def test_invalid_bus_messages_are_counted_not_answered_with_errors_of_its_own(running):
    before = running.dash.snapshot()["rejected"]["count"]
    running.probe.send_raw("fgc/rig1/camera/cam0/status", b"{not json")
    running.probe.send_raw("fgc/rig1/motor/telemetry", b'{"specversion": "1.0"}')
    wait_until(lambda: running.dash.snapshot()["rejected"]["count"] >= before + 2, 10, "two rejected messages")
    snap = running.dash.snapshot()
    assert snap["rejected"]["last"]["topic"] == "fgc/rig1/motor/telemetry"
    assert snap["rejected"]["last"]["code"] == "input.invalid_envelope"
    assert [c["label"] for c in snap["cameras"] if c["online"]] == LABELS  # nothing taken from them
    ours = [m for m in running.probe.of_type("fgc.error.v1") if m.json["source"] == "fgc/rig1/dashboard"]
    assert ours == []


# ---- hardening (issue 17) ---------------------------------------------------------------------------
def test_logout_ends_the_session_on_the_server_a_kept_cookie_no_longer_works(running):
    with running.client() as c:
        csrf = running.login(c)
        kept = c.cookies.get("fgc_session")
        assert c.get("/api/session").json()["logged_in"] is True
        assert c.post("/api/logout").json() == {"logged_in": False}
    with running.client() as thief:  # the cookie as it was before the logout, copied
        thief.cookies.set("fgc_session", kept)
        assert thief.get("/api/session").json()["logged_in"] is False
        h = {"Origin": running.url, "X-CSRF-Token": csrf}
        assert thief.post("/api/control/pause", headers=h).status_code == 401


def test_event_streams_beyond_the_cap_are_refused_and_a_closed_one_frees_its_slot(running):
    with running.client() as c:
        opened = []
        try:
            for _ in range(MAX_STREAMS):
                ctx = c.stream("GET", "/api/stream")
                r = ctx.__enter__()
                opened.append(ctx)
                assert r.status_code == 200
            over = c.get("/api/tail/stream")
            assert over.status_code == 503 and "too many open event streams" in over.json()["detail"]
        finally:
            for ctx in opened[1:]:
                ctx.__exit__(None, None, None)
        first = opened[0]
        first.__exit__(None, None, None)

        def accepted() -> bool:
            with c.stream("GET", "/api/tail/stream") as r:
                return r.status_code == 200

        wait_until(accepted, 15, "a stream accepted once the others closed")


def test_an_image_whose_header_disagrees_with_its_stored_event_is_never_decoded(running):
    cid = running.recorded.capture_ids[-2]
    real = running.dash.stored_file(cid, "cam1")  # the stored event's data
    assert (real["width"], real["height"]) == (IMAGE_W, IMAGE_H)
    forged = {**real, "capture_id": "forged-size", "width": 40_000, "height": 40_000}  # the same file
    running.probe.send(f"fgc/rig1/image/{forged['label']}/stored", "fgc.image.stored.v1", forged)
    wait_until(lambda: running.dash.stored_file("forged-size", forged["label"]), 10, "the forged stored event")
    with running.client() as c:
        r = c.get(f"/api/captures/forged-size/{forged['label']}/image", params={"format": "png"})
        assert r.status_code == 422 and "its stored event says 40000x40000" in r.json()["detail"]
        ok = c.get(f"/api/captures/{cid}/{real['label']}/image", params={"format": "png"})
        assert ok.status_code == 200  # the same file, as its own event describes it


def test_a_request_for_another_host_name_is_refused(running):
    with running.client() as c:
        assert c.get("/api/state", headers={"Host": "rebound.attacker.example"}).status_code == 400
        assert c.get("/api/state", headers={"Host": "localhost"}).status_code == 200
