"""The site dashboard's API on a real site (PostgreSQL 15, SeaweedFS, the central Mosquitto) with two
simulated rigs shipping through their uplinks and bridged live: the fleet, a rig's history, captures
across rigs with their images from S3, traces, coverage, metrics, and control with per-rig rights."""

from __future__ import annotations

import hashlib
import json

import imagecodecs
import pytest

from fgc_common.envelope import make_envelope
from fgc_common.registry import EventType
from site_dashboard.config import operator_user
from tests.harness.bus_probe import Probe
from tests.harness.wait import wait_until

from .conftest import RIGS

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]


def test_every_rig_is_listed_live_with_its_figures(fleet_site):
    with fleet_site.client() as c:

        def complete() -> bool:
            rows = {r["rig"]: r for r in c.get("/api/fleet").json()["rigs"]}
            return all(
                rows[n]["captures_per_hour"] > 0
                and rows[n]["lag_events"] is not None
                and rows[n]["disk_free_bytes"]
                and rows[n]["thumb_capture_id"]
                for n in RIGS
            )

        wait_until(complete, 120, "both rigs' captures, uplink lag and disk at the site", interval=1.0)
        rows = {r["rig"]: r for r in c.get("/api/fleet").json()["rigs"]}
        for n in RIGS:
            r = rows[n]
            assert r["online"] and r["offline_for_s"] is None
            assert r["mode"] == "scan" and r["links"] == {"postgres": "up", "s3": "up"}
            assert r["open_errors"] >= 0 and r["events_at_site"] > 0
            thumb = c.get(f"/api/captures/{n}/{r['thumb_capture_id']}/{r['thumb_label']}/thumbnail")
            assert thumb.status_code == 200 and thumb.content[:2] == b"\xff\xd8"  # the S3 store's, a JPEG
        only = c.get("/api/fleet", params={"q": "rig2"}).json()["rigs"]
        assert [r["rig"] for r in only] == ["rig2"]
        by_events = [r["rig"] for r in c.get("/api/fleet", params={"sort": "events_at_site"}).json()["rigs"]]
        assert set(RIGS) <= set(by_events)
        assert c.get("/api/fleet", params={"sort": "nonsense"}).status_code == 422
        rig = c.get("/api/rigs/rig1").json()
        assert rig["overview"]["scheduler"]["mode"] == "scan"
        assert {p["lane"] for p in rig["progress"]} >= {"events"}
        assert c.get("/api/rigs/nosuchrig").status_code == 404
        hist = c.get("/api/rigs/rig1/history", params={"span": "1h"}).json()
        assert hist["buckets"] == 60 and sum(hist["captures"]) > 0
        metrics = c.get("/metrics").text
        assert 'fgc_site_rig_online{rig="rig1"} 1.0' in metrics
        assert 'fgc_site_rig_captures_per_hour{rig="rig2"}' in metrics
        h = c.get("/healthz")
        assert h.status_code == 200 and h.json()["bus"] and h.json()["s3"]
        headers = c.get("/").headers
        assert headers["x-frame-options"] == "DENY" and "frame-ancestors 'none'" in headers["content-security-policy"]


def test_captures_of_both_rigs_with_their_images_from_s3(fleet_site):
    db = fleet_site.dash.store
    with fleet_site.client() as c:
        for rig in RIGS:

            def uploaded(rig=rig) -> bool:
                items = c.get("/api/captures", params={"rig": rig, "since": "-1h"}).json()["items"]
                return any(
                    all(f["thumb"] for f in i["files"])
                    and i["files"]
                    and all(db.image(rig, i["capture_id"], f["label"])["jxl_at_site"] for f in i["files"])
                    for i in items
                )

            wait_until(uploaded, 120, f"a capture of {rig} with every object in the S3 store", interval=1.0)
            page = c.get("/api/captures", params={"rig": rig, "since": "-1h", "limit": 50}).json()
            assert page["total"] > 0 and {i["rig"] for i in page["items"]} == {rig}
            item = next(
                i
                for i in page["items"]
                if i["files"] and all(db.image(rig, i["capture_id"], f["label"])["jxl_at_site"] for f in i["files"])
            )
            cap = c.get(f"/api/captures/{rig}/{item['capture_id']}").json()
            f = cap["files"][0]
            row = db.image(rig, item["capture_id"], f["label"])
            jxl = c.get(f["urls"]["jxl"])
            assert jxl.status_code == 200 and hashlib.sha256(jxl.content).hexdigest() == row["sha256"]
            png = c.get(f["urls"]["png"])
            assert png.headers["content-type"] == "image/png"
            img = imagecodecs.png_decode(png.content)
            assert img.shape[:2] == (row["height"], row["width"])
            assert c.get(f["urls"]["png"]).content == png.content  # from the cache the second time
            meta = json.loads(c.get(f["urls"]["metadata"]).content)
            assert meta["data"]["capture_id"] == item["capture_id"] or meta.get("capture_id") == item["capture_id"]
            thumb = c.get(f["urls"]["thumbnail"])
            assert thumb.headers["content-type"] == "image/jpeg" and thumb.content[:2] == b"\xff\xd8"
            trace = c.get(f"/api/trace/{rig}/{item['capture_id']}").json()
            steps = [s["step"] for s in trace["steps"]]
            assert "trigger" in steps and "stored" in steps and trace["move_found"]
        both = c.get("/api/captures", params={"since": "-1h", "limit": 200}).json()
        assert {i["rig"] for i in both["items"]} == set(RIGS)
        assert fleet_site.dash.objects.cache.hits >= 2
        assert c.get("/api/captures", params={"since": "yesterday-ish"}).status_code == 422
        assert c.get("/api/captures/rig1/no-such-capture").status_code == 404
        assert c.get("/api/captures/rig1/../etc").status_code == 404
        cov = {g["rig"]: g for g in c.get("/api/coverage").json()["rigs"]}
        assert set(RIGS) <= set(cov) and all(cov[r]["waypoints"] >= 1 for r in RIGS)


def test_an_operator_steers_its_rigs_only(fleet_site):
    rig1 = fleet_site.rigs["rig1"]
    alice, csrf = fleet_site.login("alice")
    with fleet_site.client() as anonymous:
        body = {"rigs": ["rig1", "rig2"], "action": "point", "heading": 5}
        assert anonymous.post("/api/control", json=body).status_code == 401
        assert alice.post("/api/control", json=body).status_code == 403  # no CSRF token
        r = alice.post("/api/control", json=body, headers={"X-CSRF-Token": csrf})
        assert r.status_code == 200, r.text
        answers = {x["rig"]: x for x in r.json()["results"]}
        assert answers["rig1"]["status"] == "accepted", answers["rig1"]
        assert answers["rig2"]["status"] == "refused" and "may not steer rig2" in answers["rig2"]["reason"]

        def at_heading() -> bool:
            t = rig1.probe.of_type("fgc.motor.telemetry.v1")
            return bool(t) and abs(t[-1].data["yaw"]["degrees"] - 5.0) < 0.5

        wait_until(at_heading, 60, "rig1's motor at yaw 5°")
        bad = alice.post(
            "/api/control", json={"rigs": ["rig1"], "action": "point", "heading": 360}, headers={"X-CSRF-Token": csrf}
        )
        assert bad.status_code == 422
        back = alice.post("/api/control", json={"rigs": ["rig1"], "action": "scan"}, headers={"X-CSRF-Token": csrf})
        assert back.json()["results"][0]["status"] == "accepted"
        recent = anonymous.get("/api/control/requests").json()["requests"]
        assert any(x["rig"] == "rig2" and x["status"] == "refused" for q in recent for x in q["results"])
    alice.close()


def test_the_central_broker_refuses_an_operator_another_rigs_control_topic(fleet_site):
    """alice's own broker user may write rig1's control topic only: a request to rig2 never reaches it."""
    site, rig2 = fleet_site.site, fleet_site.rigs["rig2"]
    users = site.broker.users()
    ca = str(site.settings.path("tls", "ca.crt"))

    def as_user(user: str) -> Probe:
        return Probe(
            "localhost",
            site.broker.tls_port,
            f"fgc/{user}/none",
            client_id=user,
            username=user,
            password=users[user],
            tls_ca=ca,
        )

    alice, ops = as_user(operator_user("alice")), as_user(operator_user("ops"))
    try:

        def request(corr: str, rig: str) -> bytes:
            env = make_envelope(
                f"fgc/{rig}/site_dashboard", EventType.CONTROL_SET, {"correlation_id": corr, "interval_s": 0.3}, 1
            )
            return json.dumps(env).encode()

        alice.send_raw("fgc/rig2/control/set", request("forged-by-alice", "rig2"))
        ops.send_raw("fgc/rig2/control/set", request("marker-from-ops", "rig2"))  # same topic, after it
        topic = "fgc/rig2/control/set"
        rig2.probe.wait_for(
            lambda msgs: any(m.topic == topic and b"marker-from-ops" in m.payload for m in msgs),
            timeout=30,
            what="ops' request at rig2",
        )
        assert not [m for m in rig2.probe.on_topic(topic) if b"forged-by-alice" in m.payload]
    finally:
        alice.close()
        ops.close()


def test_a_request_a_rig_cannot_take_in_time_says_so(fleet_site):
    """rig2's link cut: ops' request gets no answer, and the dashboard says when it expires (never late)."""
    rig2 = fleet_site.rigs["rig2"]
    ops, csrf = fleet_site.login("ops")
    rig2.mqtt_proxy.enable(False)
    try:
        # the interval rig2 already has: whether it arrives late (within its expiry) or never, nothing changes
        body = {"rigs": ["rig2"], "action": "interval", "seconds": 0.3}
        x = ops.post("/api/control", json=body, headers={"X-CSRF-Token": csrf}).json()["results"][0]
        assert x["status"] == "no_answer" and "expires at" in x["reason"]
        assert x["expires_ms"] == x["sent_ms"] + 60_000
    finally:
        rig2.mqtt_proxy.enable(True)
        ops.close()
    with fleet_site.client() as c:
        wait_until(
            lambda: {r["rig"]: r for r in c.get("/api/fleet").json()["rigs"]}["rig2"]["online"],
            120,
            "rig2 online again",
        )


def test_headers_host_check_and_login_redirect_as_on_the_rig_dashboard(fleet_site):
    with fleet_site.client() as c:
        r = c.get("/")
        assert r.status_code == 200
        assert "script-src 'self'" in r.headers["content-security-policy"]
        assert r.headers["x-frame-options"] == "DENY" and r.headers["x-content-type-options"] == "nosniff"
        assert c.get("/", headers={"Host": "rebound.example.org"}).status_code == 400  # DNS rebinding
        for target in ("/\\evil.example", "//evil.example", "https://evil.example"):
            page = c.get("/login", params={"next": target}).text
            assert 'data-next="/"' in page, (target, page[:500])
