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
from fgc_common.config import load_config
from recorder.query import StoredEvent
from tests.dashboard.events import Sequence

REPO = Path(__file__).resolve().parents[2]


# ---- login --------------------------------------------------------------------------------------------
def test_the_password_file_is_created_once_with_mode_0600_and_then_read(tmp_path, caplog):
    path = tmp_path / "credentials" / "dashboard_login.password"
    first = load_or_create_password(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and len(first) >= 20
    assert str(path) in caplog.text and first in caplog.text  # printed once, with its path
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


def test_failed_logins_are_limited_for_a_window():
    now = [0.0]
    lim = LoginLimiter(lambda: now[0])
    for _ in range(MAX_FAILURES):
        assert not lim.blocked()
        lim.failed()
    assert lim.blocked()
    now[0] = 61.0
    assert not lim.blocked()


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
    lines = [
        f"{k} = {v!r}".replace("'", '"').replace("False", "false").replace("True", "true") for k, v in table.items()
    ]
    p.write_text("[dashboard]\n" + "\n".join(lines) + "\n")
    return build(load_config("dashboard", DashboardSettings, p))


def test_bound_to_another_address_every_page_and_read_needs_the_login(tmp_path):
    from dashboard.app import create_app
    from dashboard.auth import Sessions

    dash = _dashboard(tmp_path, host="0.0.0.0", login_password_file=str(tmp_path / "pw"))
    assert dash.reads_open is False
    dash.sessions = Sessions("a long password", 60)
    with TestClient(create_app(dash), base_url="http://rig:8080") as c:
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
        assert c.get("/api/state").status_code == 200 and c.get("/").status_code == 200  # the cookie now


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
