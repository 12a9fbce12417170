"""Pure parts of the dashboard's shell: login sessions and CSRF checks, path containment and the image
cache, the trace assembly, the [dashboard] table of the shipped configs, and the read policy."""

from __future__ import annotations

import json
import os
import socket
import stat
from pathlib import Path

import imagecodecs
import numpy as np
import pytest
from fastapi.testclient import TestClient

from dashboard.auth import MAX_FAILURES, LoginLimiter, Sessions, load_or_create_password, same_origin
from dashboard.config import DashboardSettings, is_loopback, resolve_paths
from dashboard.images import ImageCache, contained, render
from dashboard.trace import build_trace
from dashboard.web_safety import jxl_size, local_target, script_json
from fgc_common.config import load_config
from recorder.query import StoredEvent
from tests.dashboard.events import Sequence

REPO = Path(__file__).resolve().parents[2]


# ---- login --------------------------------------------------------------------------------------------
def test_the_password_file_is_created_once_with_mode_0600_and_then_read(tmp_path, caplog):
    path = tmp_path / "credentials" / "dashboard_login.password"
    first = load_or_create_password(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and len(first) >= 40  # 256 random bits
    assert str(path) in caplog.text  # where to read it: the path, never the password itself
    assert first not in caplog.text and first[:12] not in caplog.text
    caplog.clear()
    assert load_or_create_password(path) == first and first not in caplog.text
    path.write_text("short\n")
    with pytest.raises(ValueError, match="at least 8"):
        load_or_create_password(path)


def test_sessions_are_signed_expire_and_die_with_a_new_password():
    s = Sessions("correct horse battery", max_age_s=60)
    cookie, session = s.issue()
    assert s.read(cookie) == session and len(session.csrf) >= 24
    assert s.read(cookie[:-2] + ("A" if cookie[-2] != "A" else "B") + cookie[-1]) is None
    assert s.read("") is None and s.read("garbage") is None
    assert Sessions("another password!", 60).read(cookie) is None
    assert Sessions("correct horse battery", max_age_s=-1).read(cookie) is None  # expired
    assert s.check_password("correct horse battery") and not s.check_password("correct horse")


def test_a_session_ended_on_the_server_no_longer_logs_in_with_its_cookie():
    s = Sessions("correct horse battery", max_age_s=60)
    cookie, session = s.issue()
    other, _ = s.issue()
    s.end(session)
    assert s.read(cookie) is None and s.read(other) is not None  # the copied cookie is dead, not the other
    assert Sessions("correct horse battery", 60).read(other) is None  # a restart ends every session


@pytest.mark.parametrize(
    ("origin", "referer", "host", "ok"),
    [
        ("http://127.0.0.1:8080", None, "127.0.0.1:8080", True),
        (None, "http://127.0.0.1:8080/controls", "127.0.0.1:8080", True),
        ("http://evil.example", "http://127.0.0.1:8080/", "127.0.0.1:8080", False),
        ("null", None, "127.0.0.1:8080", False),
        (None, None, "127.0.0.1:8080", False),
        ("http://127.0.0.1:8081", None, "127.0.0.1:8080", False),
        ("file:///etc", None, "127.0.0.1:8080", False),
        ("http://127.0.0.1:8080", None, None, False),
    ],
)
def test_same_origin(origin, referer, host, ok):
    assert same_origin(origin, referer, host) is ok


def test_failed_logins_are_limited_for_a_window_per_client():
    now = [0.0]
    lim = LoginLimiter(lambda: now[0])
    for _ in range(MAX_FAILURES):
        assert not lim.blocked("10.0.0.66")
        lim.failed("10.0.0.66")
    assert lim.blocked("10.0.0.66")
    assert not lim.blocked("10.0.0.5")  # the operator's laptop is not locked out by another machine
    now[0] = 61.0
    assert not lim.blocked("10.0.0.66")


@pytest.mark.parametrize(
    ("target", "where"),
    [
        ("/controls", "/controls"),
        ("/captures?camera=cam1", "/captures?camera=cam1"),
        ("//evil.com", "/"),
        ("/\\evil.com", "/"),
        ("/\\/evil.com", "/"),
        ("\\\\evil.com", "/"),
        ("https://evil.com/", "/"),
        ("javascript:alert(1)", "/"),
        ("/\t/evil.com", "/"),
        ("/\n/evil.com", "/"),
        ("", "/"),
        (None, "/"),
    ],
)
def test_after_login_only_a_path_of_this_site(target, where):
    assert local_target(target) == where


def test_json_in_a_script_block_cannot_end_it_and_parses_back_the_same():
    value = {"m": "</script><script>alert(1)</script>", "c": "<!-- & -->", "s": "a\u2028b\u2029c", "ok": [1, 2.5]}
    text = script_json(value)
    assert not any(ch in text for ch in "<>&\u2028\u2029")
    assert json.loads(text) == value


@pytest.mark.parametrize("shape", [(24, 32), (240, 320), (1, 1), (777, 1333), (2048, 16), (480, 640, 3)])
def test_the_jxl_size_is_read_from_the_header(shape):
    img = np.zeros(shape, np.uint8)
    for kw in ({"lossless": True}, {"level": 80}):
        assert jxl_size(bytes(imagecodecs.jpegxl_encode(img, **kw))) == (shape[1], shape[0])


def test_an_image_that_disagrees_with_its_event_or_is_too_large_is_never_decoded(tmp_path):
    from dashboard.images import check_size

    p = tmp_path / "1.jxl"
    p.write_bytes(imagecodecs.jpegxl_encode(np.zeros((32, 24), np.uint8), lossless=True))
    cache = ImageCache(4, 10**6, decode_slots=1, max_pixels=1000)
    assert cache.get(p, "Mono8", "png", (24, 32))  # 768 pixels, as its event says
    with pytest.raises(ValueError, match="its stored event says 4000x3000"):
        cache.get(p, "Mono8", "jpeg", (4000, 3000))
    with pytest.raises(ValueError, match="exceeds the 100 pixels"):
        check_size(p.read_bytes(), (24, 32), 100)
    with pytest.raises(ValueError, match="not a JPEG XL"):
        check_size(b"GIF89a", None, 100)


# ---- files --------------------------------------------------------------------------------------------
def test_containment_resolves_dotdot_and_symlinks(tmp_path):
    root, outside = tmp_path / "data", tmp_path / "outside"
    (root / "cam0").mkdir(parents=True)
    outside.mkdir()
    good = root / "cam0" / "1.jxl"
    good.write_bytes(b"x")
    (outside / "2.jxl").write_bytes(b"secret")
    os.symlink(outside / "2.jxl", root / "cam0" / "2.jxl")
    os.symlink(outside, root / "cam9")
    assert contained(root, good, ".jxl") == good.resolve()
    assert contained(root, root / "cam0" / ".." / "cam0" / "1.jxl", ".jxl") == good.resolve()
    assert contained(root, root / ".." / "outside" / "2.jxl", ".jxl") is None
    assert contained(root, root / "cam0" / "2.jxl", ".jxl") is None  # a symlink out of the tree
    assert contained(root, root / "cam9" / "2.jxl", ".jxl") is None  # a directory symlink out
    assert contained(root, "/etc/passwd", ".jxl") is None and contained(root, "/etc/passwd", "passwd") is None
    assert contained(root, good, ".thumb.jpg") is None  # the wrong kind of file
    assert contained(root, root / "cam0", "") is None  # a directory
    assert contained(root, root / "cam0" / "nope.jxl", ".jxl") is None
    assert contained(root, "bad\0path", ".jxl") is None


def test_render_mono16_rgb_and_bayer_and_the_cache_bound(tmp_path):
    mono16 = (np.arange(16 * 8, dtype=np.uint16).reshape(16, 8) * 500).astype(np.uint16)
    png = render(imagecodecs.jpegxl_encode(mono16, lossless=True), "Mono16", "png")
    assert np.array_equal(imagecodecs.png_decode(png), (mono16 >> 8).astype(np.uint8))
    rgb = np.zeros((8, 6, 3), np.uint8)
    rgb[..., 0] = 200
    assert imagecodecs.png_decode(render(imagecodecs.jpegxl_encode(rgb, lossless=True), "RGB8", "png"))[0, 0, 0] == 200
    bayer = np.full((8, 8), 100, np.uint8)
    assert imagecodecs.png_decode(render(imagecodecs.jpegxl_encode(bayer, lossless=True), "BayerRG8", "png")).shape == (
        4,
        4,
        3,
    )
    paths = []
    for i in range(4):
        p = tmp_path / f"{i}.jxl"
        p.write_bytes(imagecodecs.jpegxl_encode(np.full((32, 32), i * 50, np.uint8), lossless=True))
        paths.append(p)
    cache = ImageCache(max_items=2, max_bytes=10**6)
    first = cache.get(paths[0], "Mono8", "jpeg")
    assert cache.get(paths[0], "Mono8", "jpeg") == first and cache.hits == 1
    for p in paths[1:]:
        cache.get(p, "Mono8", "jpeg")
    assert cache.size[0] == 2 and cache.misses == 4
    cache.get(paths[0], "Mono8", "jpeg")
    assert cache.misses == 5  # the oldest was dropped
    tiny = ImageCache(max_items=10, max_bytes=len(first) + 10)
    for p in paths:
        tiny.get(p, "Mono8", "png")
        tiny.get(p, "Mono8", "jpeg")
    assert tiny.size[1] <= len(first) + 10
    with pytest.raises(ValueError):
        render(b"not a jpeg xl file", "Mono8", "png")


# ---- trace --------------------------------------------------------------------------------------------
def stored(seq: Sequence) -> list[StoredEvent]:
    out = []
    for i, (topic, env, retained, at) in enumerate(seq.events):
        out.append(
            StoredEvent(
                env["id"],
                env["type"],
                env["source"],
                env["sequence"],
                env["time"],
                at,
                at,
                topic,
                retained,
                env["data"].get("capture_id"),
                json.dumps(env).encode(),
                pos=i + 1,
            )
        )
    return out


def test_the_trace_runs_from_the_move_through_settle_to_each_stored_image():
    seq = Sequence()
    seq.move("mv-other", 99.0)  # an older move: not part of this capture
    seq.after(500).move("mv-1", 30.0, 10.0)
    seq.scheduler(phase="moving", target={"yaw_deg": 30.0, "pitch_deg": 10.0, "command_id": "mv-1"})
    seq.after(5).emit("motor_gateway", "fgc.motor.event.v1", {"kind": "accepted", "command_id": "mv-1"})
    seq.emit("motor_gateway", "fgc.motor.event.v1", {"kind": "accepted", "command_id": "mv-other"})
    for i in range(5):
        seq.after(50).telemetry(6.0 * i, 2.0 * i, still=False)
    seq.after(50).telemetry(30.0, 10.0, still=True)
    seq.scheduler(phase="settling", target={"yaw_deg": 30.0, "pitch_deg": 10.0, "command_id": "mv-1"})
    seq.after(150).telemetry(30.0, 10.0, still=True)
    seq.scheduler(phase="triggering", target={"yaw_deg": 30.0, "pitch_deg": 10.0, "command_id": "mv-1"})
    events = stored(seq)
    move = next(e for e in events if e.data.get("command_id") == "mv-1" and e.type == "fgc.motor.cmd.v1")
    cap = Sequence(seq.now + 1)
    cap._seq = dict(seq._seq)
    cap.capture("c1", 30.0, 10.0, ["cam0", "cam1"], grid_index=3)
    cap_events = stored(cap)
    tr = build_trace("c1", cap_events, move, events)
    steps = [s["step"] for s in tr["steps"]]
    assert steps == [
        "command",
        "phase",
        "motor",
        "telemetry",
        "telemetry",
        "phase",
        "phase",
        "trigger",
        "frame",
        "frame",
        "stored",
        "stored",
    ]
    assert tr["stored_labels"] == ["cam0", "cam1"] and tr["telemetry_samples"] == 7 and tr["move_found"]
    assert tr["steps"][0]["delta_ms"] == 0 and all(s["delta_ms"] >= 0 for s in tr["steps"])
    assert tr["steps"][-1]["since_start_ms"] == tr["total_ms"] and "at rest" in tr["steps"][4]["what"]
    alone = build_trace("c1", cap_events, None)
    assert [s["step"] for s in alone["steps"]][0] == "trigger" and not alone["move_found"]


# ---- config and read policy ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["sim.toml", "rig.example.toml"])
def test_the_shipped_dashboard_tables_validate_and_borrow_the_other_tables_paths(name):
    cfg = load_config("dashboard", DashboardSettings, REPO / "config" / name)
    paths = resolve_paths(cfg)
    assert paths.output_dir.name == "data" and paths.db_path.name == "events.sqlite"
    assert cfg.service.port == 8080


def test_a_typo_in_the_dashboard_table_names_the_key(tmp_path):
    from fgc_common.config import ConfigError

    p = tmp_path / "bad.toml"
    p.write_text('[dashboard]\nhots = "127.0.0.1"\n')
    with pytest.raises(ConfigError, match="hots"):
        load_config("dashboard", DashboardSettings, p)


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("localhost", True),
        ("::1", True),
        ("127.0.4.2", True),
        ("0.0.0.0", False),
        ("::", False),
        ("192.168.1.10", False),
        ("rig.local", False),
    ],
)
def test_which_addresses_count_as_loopback(host, loopback):
    assert is_loopback(host) is loopback


def _dashboard(tmp_path, **table):
    from dashboard.service import build

    p = tmp_path / "rig.toml"
    tls_dir = table.pop("mosquitto_tls_dir", None)
    lines = [json_toml(k, v) for k, v in table.items()]
    text = "[dashboard]\n" + "\n".join(lines) + "\n"
    if tls_dir:
        text += f"[mosquitto]\n{json_toml('tls_dir', tls_dir)}\n"
    p.write_text(text)
    return build(load_config("dashboard", DashboardSettings, p))


def json_toml(key: str, value) -> str:
    """key = value as TOML (for the strings, numbers and booleans these tests set, JSON's literals fit)."""
    return f"{key} = {json.dumps(value)}"


@pytest.fixture(scope="module")
def test_ca(tmp_path_factory) -> Path:
    """A CA and a server certificate for rig, localhost and 127.0.0.1 (deploy/mosquitto/certs.sh, as make certs)."""
    import subprocess

    from fgc_common.provision import CERTS_SCRIPT

    where = tmp_path_factory.mktemp("tls")
    subprocess.run(["bash", str(CERTS_SCRIPT), "server", str(where), "rig", "localhost", "127.0.0.1"], check=True)
    return where


def test_beyond_loopback_without_a_tls_pair_the_dashboard_refuses_to_start(tmp_path):
    from fgc_common.config import ConfigError

    empty = tmp_path / "no-tls"
    for table in (
        {"host": "0.0.0.0"},
        {"host": "192.168.1.10"},
        {"host": "0.0.0.0", "tls_cert": str(empty / "server.crt")},
    ):
        with pytest.raises(ConfigError, match=r"serves only HTTPS.*does not exist"):
            _dashboard(tmp_path, login_password_file=str(tmp_path / "pw"), **table, mosquitto_tls_dir=str(empty))
    (tmp_path / "bad.crt").write_text("not a certificate")
    (tmp_path / "bad.key").write_text("not a key")
    with pytest.raises(ConfigError, match="cannot use the TLS pair"):
        _dashboard(tmp_path, host="0.0.0.0", tls_cert=str(tmp_path / "bad.crt"), tls_key=str(tmp_path / "bad.key"))
    assert _dashboard(tmp_path, host="127.0.0.1", mosquitto_tls_dir=str(empty)).tls is None  # loopback: HTTP


def test_bound_to_another_address_every_page_and_read_needs_the_login(tmp_path, test_ca):
    from dashboard.app import create_app
    from dashboard.auth import Sessions

    dash = _dashboard(
        tmp_path, host="0.0.0.0", login_password_file=str(tmp_path / "pw"), mosquitto_tls_dir=str(test_ca)
    )
    assert dash.reads_open is False and dash.tls is not None and dash.tls.cert == test_ca / "server.crt"
    assert {"rig", "localhost", "127.0.0.1"} <= set(dash.allowed_hosts)  # the certificate's names
    dash.sessions = Sessions("a long password", 60)
    with TestClient(create_app(dash), base_url="https://rig:8080") as c:
        assert c.get("/api/state").status_code == 401
        assert c.get("/api/captures").status_code == 401
        assert c.get("/metrics").status_code == 401
        r = c.get("/", follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"] == "/login?next=/"
        assert c.get("/coverage", follow_redirects=False).status_code == 303
        assert c.get("/login").status_code == 200  # the one page open to all
        assert c.get("/healthz").status_code == 503  # health checks need no login; the bus is not up here
        assert c.get("/api/state", headers={"Authorization": "Bearer a long password"}).status_code == 200
        assert (
            c.post("/api/login", json={"password": "a long password"}, headers={"Origin": "http://evil"}).status_code
            == 403
        )
        login = c.post("/api/login", json={"password": "a long password"})
        assert login.status_code == 200 and login.json()["csrf"]
        cookie = login.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie and "path=/" in cookie
        assert "secure" in cookie  # served over TLS: the cookie never goes out in clear
        assert c.get("/api/state").status_code == 200 and c.get("/").status_code == 200  # the cookie now


def test_every_response_carries_the_security_headers_and_a_foreign_host_is_refused(tmp_path, test_ca):
    from dashboard.app import create_app
    from dashboard.auth import Sessions

    dash = _dashboard(
        tmp_path, host="0.0.0.0", login_password_file=str(tmp_path / "pw"), mosquitto_tls_dir=str(test_ca)
    )
    dash.sessions = Sessions("a long password", 60)
    with TestClient(create_app(dash), base_url="https://rig:8080") as c:
        for path in ("/login", "/", "/api/state", "/static/app.js", "/nope", "/healthz", "/openapi.json"):
            r = c.get(path, follow_redirects=False)
            h, csp = r.headers, r.headers["content-security-policy"]
            assert "script-src 'self'" in csp and "unsafe-inline" not in csp and "frame-ancestors 'none'" in csp, path
            assert h["x-frame-options"] == "DENY" and h["x-content-type-options"] == "nosniff", path
            assert h["referrer-policy"] == "no-referrer" and h["strict-transport-security"], path
        refused = c.get("/login", headers={"Host": "attacker.example"})  # a rebound DNS name
        assert refused.status_code == 400 and refused.headers["x-frame-options"] == "DENY"
        r = c.get("/login", params={"next": "/\\evil.com"})
        assert 'data-next="/"' in r.text


def test_wrong_bearer_tokens_count_as_failed_logins_of_that_client_only(tmp_path, test_ca):
    from dashboard.app import create_app
    from dashboard.auth import Sessions

    dash = _dashboard(
        tmp_path, host="0.0.0.0", login_password_file=str(tmp_path / "pw"), mosquitto_tls_dir=str(test_ca)
    )
    dash.sessions = Sessions("a long password", 60)
    app = create_app(dash)
    guesser = TestClient(app, base_url="https://rig:8080", client=("10.0.0.66", 40000))
    operator = TestClient(app, base_url="https://rig:8080", client=("10.0.0.5", 40000))
    with guesser, operator:
        for i in range(MAX_FAILURES):
            assert guesser.get("/api/state", headers={"Authorization": f"Bearer guess{i}"}).status_code == 401
        right = {"Authorization": "Bearer a long password"}
        assert guesser.get("/api/state", headers=right).status_code == 429  # the right one too, now
        assert guesser.post("/api/login", json={"password": "a long password"}).status_code == 429
        assert operator.get("/api/state", headers=right).status_code == 200  # another client: not locked out
        assert operator.post("/api/login", json={"password": "a long password"}).status_code == 200


def test_a_taken_port_fails_the_start_with_a_clear_message(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        dash = _dashboard(tmp_path, port=port, login_password_file=str(tmp_path / "pw"))
        with pytest.raises(RuntimeError, match=f"cannot listen on 127.0.0.1:{port}"):
            dash.start()


def test_the_control_identity_is_its_own_broker_user():
    from dashboard.service import broker_as
    from fgc_common.config import BrokerSettings

    viewer = BrokerSettings(host="127.0.0.1", port=1884, username="viewer", password="viewer-secret")
    control = broker_as(viewer, "dashboard_control")
    assert (control.username, control.host, control.port) == ("dashboard_control", "127.0.0.1", 1884)
    assert control.password != viewer.password  # never the viewer's password under another name
    assert broker_as(viewer, "viewer") is viewer


def test_two_connections_with_their_own_client_ids(tmp_path):
    dash = _dashboard(tmp_path, control_username="ops_ctl", login_password_file=str(tmp_path / "pw"))
    assert dash.bus.client_id == "fgc-rig1-dashboard" and dash.bus.options.announce
    assert dash.control_bus.client_id == "fgc-rig1-dashboard-control" and not dash.control_bus.options.announce
    assert dash.control_bus.broker.username == "ops_ctl" and dash.viewer_user == "dashboard"


def test_events_seeded_from_the_store_pass_the_same_checks_as_the_bus(tmp_path):
    """A store written by an older recorder may hold a retained fgc.error copy or an event on a wrong
    topic: seeding shows neither."""
    from dataclasses import replace

    from fgc_common.schemas import store as schema_store
    from recorder.classify import EventRow, Received, classify
    from recorder.store import EventStore

    seq = Sequence()
    rows = []
    for i, msg in enumerate(("a live error", "a retained copy", "on another topic")):
        env = seq.after(10).error("scheduler", "input.invalid_data", msg)
        row = classify(Received("fgc/rig1/error", json.dumps(env).encode(), False, seq.now), schema_store(), "rig1")
        assert isinstance(row, EventRow)
        rows.append(row if i == 0 else replace(row, retained=True) if i == 1 else replace(row, topic="fgc/rig1/x"))
    db = EventStore(tmp_path / "events.sqlite", "NORMAL")
    db.open()
    with db.transaction():
        db.insert_events(rows)
    db.close()
    dash = _dashboard(tmp_path, db_path=str(tmp_path / "events.sqlite"), login_password_file=str(tmp_path / "pw"))
    dash._seed()
    assert [e["message"] for e in dash.snapshot()["errors"]] == ["a live error"]


def test_the_captures_form_and_paging_are_checked_once_for_both_dashboards():
    from dashboard.captures import FORM_ERRORS, CaptureForm, Paging

    def form(**fields: str) -> CaptureForm:
        blank = dict.fromkeys(("since", "until", "camera", "grid_index", "yaw", "pitch"), "")
        return CaptureForm(blank | fields, 40)

    f = form(since="0", camera="cam1", grid_index="3", yaw="-12.5").filters()
    assert (f.since_ms, f.until_ms, f.camera, f.grid_index, f.yaw, f.pitch) == (0, None, "cam1", 3, -12.5, None)
    assert form(camera="cam1", yaw="2", rig="rig1").qs == "camera=cam1&yaw=2&rig=rig1"  # what the pager keeps
    for bad, said in (
        ({"since": "soon"}, "not a time"),
        ({"until": "-1e20d"}, "not a time: '-1e20d'"),
        ({"until": str(2**60)}, "out of range"),
        ({"grid_index": "123456789012"}, "grid index"),
        ({"yaw": "nan"}, "yaw"),
        ({"pitch": "1e400"}, "pitch"),
        ({"camera": "cam 1"}, "not a camera label"),
    ):
        with pytest.raises(FORM_ERRORS, match=said):
            form(**bad).filters()
    assert Paging(0, 20).links(45) == {"next_offset": 20, "prev_offset": None}
    assert Paging(40, 20).links(45) == {"next_offset": None, "prev_offset": 20}
    assert Paging(10, 20).links(45) == {"next_offset": 30, "prev_offset": 0}
