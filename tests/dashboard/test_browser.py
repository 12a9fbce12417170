"""The dashboard in headless Debian Chromium (Playwright, no browser download), with the whole simulated
rig running as real processes: broker, motor-sim over a pty, motor-gateway, scheduler, four Aravis fake
cameras, the C++ camera-service, encoder-worker, recorder and the dashboard itself (`python -m dashboard`).
One rig for the module; the tests run in order (the camera is killed last). Screenshots, desktop and
phone width, go to the module's tmp dir (FGC_DASHBOARD_SCREENSHOT=docs/dashboard.png also writes the
README's picture)."""

from __future__ import annotations

import os
import re
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from tests.camera_service.conftest import BINARY, camera_entry
from tests.dashboard.conftest import write_config
from tests.harness.broker import Broker, free_port
from tests.harness.bus_probe import Probe
from tests.harness.chromium import CHROMIUM, chromium
from tests.harness.fake_cameras import FakeCameras, skip_reason, start_fake_cameras
from tests.harness.stack import Stack
from tests.harness.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

FIRST_ADDR = 91  # 127.0.<FGC_TEST_NET>.91..94: apart from the other tests' cameras (the faults keep .61.. all session)
FORMATS = ("Mono8", "Mono8", "Mono16", "RGB8")
LABELS = ["cam0", "cam1", "cam2", "cam3"]
DESKTOP = {"width": 1280, "height": 1000}
PHONE = {"width": 390, "height": 844}


@dataclass
class Rig:
    url: str
    stack: Stack
    cams: FakeCameras
    probe: Probe
    password: str
    shots: Path


@pytest.fixture(scope="module")
def rig(tmp_path_factory) -> Iterator[Rig]:
    if skip_reason():
        pytest.skip(skip_reason())
    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built (make build)")
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed (apt-get install chromium; make setup does it)")
    tmp = tmp_path_factory.mktemp("browser")
    broker = Broker(tmp / "mosquitto").start()
    probe = Probe(broker.host, broker.port, client_id="fgc-test-browser-probe")
    cams = start_fake_cameras(4, first=FIRST_ADDR, logdir=tmp / "logs")
    port = free_port()
    cfg = write_config(
        tmp,
        broker,
        camera_service={"cameras": [camera_entry(lb, c.host, f, 320, 240) for lb, c, f in zip(LABELS, cams, FORMATS)]},
        scheduler={
            "interval_s": 0.3,
            "settle_ms": 100,
            "restore_wait_s": 0.5,
            "trigger_timeout_s": 5.0,
            "grid": {"yaw_deg": [-20.0, 0.0, 20.0], "pitch_deg": [0.0, 10.0]},
        },
        encoder_worker={"instance": "browser", "effort": 1},
        dashboard={"port": port, "stream_period_s": 0.5},
    )
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("FGC_CONFIG", None)
    stack = Stack(cfg, tmp / "logs", env)
    try:
        stack.start("recorder")
        probe.wait_type("fgc.service.status.v1", timeout=20, where=lambda m: m.topic.endswith("/recorder/status"))
        for name in ("encoder_worker", "camera_service", "motor_sim", "motor_gateway", "scheduler"):
            stack.start(name)
        stack.start("dashboard", command=[sys.executable, "-m", "dashboard", "--config", str(cfg)])
        url = f"http://127.0.0.1:{port}"

        def up() -> bool:
            try:
                return httpx.get(url + "/healthz", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        wait_until(up, 30, f"the dashboard at {url}; log:\n{stack.log('dashboard')[-2000:]}")
        password = (tmp / "run" / "credentials" / "dashboard_login.password").read_text().strip()
        yield Rig(url, stack, cams, probe, password, tmp / "screenshots")
    finally:
        stack.stop_all()
        cams.stop_all()
        probe.close()
        broker.stop()


@pytest.fixture(scope="module")
def browser(rig):
    with chromium() as b:
        yield b


@pytest.fixture
def page(browser):
    ctx = browser.new_context(viewport=DESKTOP)
    pg = ctx.new_page()
    pg.set_default_timeout(30_000)
    yield pg
    ctx.close()


def shot(rig: Rig, page, name: str) -> Path:
    rig.shots.mkdir(parents=True, exist_ok=True)
    path = rig.shots / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path


def yaw_on_page(page) -> float | None:
    m = re.match(r"(-?\d+\.\d+)°", page.text_content("#yaw-value") or "")
    return float(m.group(1)) if m else None


def test_overview_shows_yaw_changing_live_and_all_four_cameras_online(rig, page):
    page.goto(rig.url + "/")
    for lb in LABELS:
        page.wait_for_selector(f'.camera[data-label="{lb}"][data-online="1"]', timeout=60_000)
    page.wait_for_function("() => document.querySelector('#live-dot').classList.contains('on')")
    page.wait_for_function("() => /-?\\d+\\.\\d+°/.test(document.querySelector('#yaw-value').textContent)")
    seen = {yaw_on_page(page)}

    def yaw_moved() -> bool:  # the scan moves yaw; the page follows, no reload
        seen.add(yaw_on_page(page))
        return len(seen) >= 3

    wait_until(yaw_moved, 30, f"yaw on the page to change (seen {seen})", interval=0.3)
    page.wait_for_selector('.camera[data-label="cam0"] img.thumb', timeout=30_000)
    assert page.text_content("#sched-mode").startswith("scan")
    assert page.locator('#services [data-service="scheduler"]').text_content() == "online"
    desktop = shot(rig, page, "overview-desktop")
    page.set_viewport_size(PHONE)
    page.wait_for_timeout(700)
    phone = shot(rig, page, "overview-phone")
    width = page.evaluate("() => document.documentElement.scrollWidth")
    assert width <= PHONE["width"] + 1, f"the overview scrolls sideways on a phone ({width}px wide)"
    assert desktop.stat().st_size > 10_000 and phone.stat().st_size > 10_000
    target = os.environ.get("FGC_DASHBOARD_SCREENSHOT")
    if target:
        page.set_viewport_size(DESKTOP)
        page.wait_for_timeout(700)
        page.screenshot(path=target, full_page=False)


def test_the_mosaic_fills_with_thumbnails(rig, page):
    page.goto(rig.url + "/coverage")

    def filled() -> int:
        page.reload()
        return page.evaluate(
            "() => [...document.querySelectorAll('td.cell')].filter(td => [...td.querySelectorAll('img')]"
            ".some(i => i.complete && i.naturalWidth > 0)).length"
        )

    wait_until(lambda: filled() == 6, 90, "a thumbnail at all 6 waypoints", interval=2.0)
    assert "6 of 6 waypoints" in page.text_content("#coverage-summary")
    shot(rig, page, "coverage-desktop")


def test_the_trace_of_a_capture_lists_its_four_stored_images(rig, page):
    def complete() -> str | None:
        items = httpx.get(rig.url + "/api/captures", params={"limit": 50}).json()["items"]
        done = [i for i in items if i["complete"] and len(i["files"]) == 4]
        return done[0]["capture_id"] if done else None

    cid = wait_until(complete, 60, "a capture with four stored images")
    page.goto(f"{rig.url}/trace/{cid}")
    assert page.text_content("#stored-labels") == ", ".join(LABELS)
    assert page.locator("#trace tr.step-stored").count() == 4
    assert page.locator("#trace tr.step-frame").count() == 4
    assert page.locator("#trace tr.step-trigger").count() == 1
    assert page.locator("#trace tr.step-command").count() == 1  # the move that led to it
    shot(rig, page, "trace-desktop")
    page.goto(f"{rig.url}/captures/{cid}")
    page.wait_for_function("() => [...document.querySelectorAll('figure img')].every(i => i.naturalWidth > 0)")
    assert page.locator("figure.image").count() == 4  # every full image decoded on the server
    page.goto(f"{rig.url}/captures?camera=cam2")
    assert page.locator("#capture-list tbody tr").count() >= 1
    assert page.text_content("#captures-summary").split()[0].isdigit()
    shot(rig, page, "captures-desktop")
    page.set_viewport_size(PHONE)
    for path in ("/captures", f"/trace/{cid}", f"/captures/{cid}", "/coverage", "/controls", "/tail"):
        page.goto(rig.url + path)
        width = page.evaluate("() => document.documentElement.scrollWidth")
        assert width <= PHONE["width"] + 1, f"{path} scrolls sideways on a phone ({width}px wide)"
    shot(rig, page, "tail-phone")


def test_without_login_the_control_is_refused_and_the_rig_does_not_move(rig, page):
    sets_before = len(rig.probe.of_type("fgc.control.set.v1"))
    page.goto(rig.url + "/controls")
    assert page.is_visible("#login-needed")
    page.fill("#heading", "135")
    page.click("#point")
    page.wait_for_function("() => document.querySelector('#control-result').dataset.status")
    assert page.get_attribute("#control-result", "data-status") == "401"
    assert "refused (401)" in page.text_content("#control-result")
    page.wait_for_timeout(3000)  # nothing may follow a refused control
    assert len(rig.probe.of_type("fgc.control.set.v1")) == sets_before
    states = rig.probe.of_type("fgc.scheduler.state.v1")
    assert states and states[-1].data["control_code"] == 0
    moves = [m.data for m in rig.probe.of_type("fgc.motor.cmd.v1") if m.data["action"] == "move"]
    assert all(abs(m["yaw_deg"]) <= 20.0 for m in moves), "the rig moved off the scan grid"


def test_after_login_point_to_heading_135_moves_the_rig_and_the_page_follows(rig, page):
    page.goto(rig.url + "/login?next=/controls")
    page.fill("#password", rig.password)
    page.click("#login-submit")
    page.wait_for_url(rig.url + "/controls")
    assert not page.is_visible("#login-needed")
    shot(rig, page, "controls-desktop")
    page.fill("#heading", "135")
    page.click("#point")
    page.wait_for_function("() => document.querySelector('#control-result').dataset.status")
    assert page.get_attribute("#control-result", "data-status") == "200", page.text_content("#control-result")
    assert page.text_content("#control-result").startswith("accepted")
    page.goto(rig.url + "/")
    page.wait_for_function("() => document.querySelector('#sched-mode').textContent.startsWith('point')")
    page.wait_for_function(
        "() => Math.abs(parseFloat(document.querySelector('#yaw-value').textContent) - 135) < 0.2", timeout=60_000
    )
    assert page.text_content("#sched-next") == "heading 135.0°"
    shot(rig, page, "overview-pointing")
    sets = rig.probe.of_type("fgc.control.set.v1")
    assert sets[-1].data["target_hdg"] == 135.0 and sets[-1].json["source"] == "fgc/rig1/dashboard"


def test_a_killed_camera_turns_offline_on_the_page_within_seconds(rig, page):
    page.goto(rig.url + "/")
    page.wait_for_selector('.camera[data-label="cam3"][data-online="1"]')
    rig.cams[3].kill()
    killed = time.monotonic()
    page.wait_for_selector('.camera[data-label="cam3"][data-online="0"]', timeout=30_000)
    took = time.monotonic() - killed
    assert page.locator('.camera[data-label="cam3"] .camera-state').text_content() == "offline"
    assert page.locator('.camera[data-online="1"]').count() == 3
    shot(rig, page, "overview-camera-lost")
    print(f"cam3 offline on the page {took:.1f} s after its fake device was killed")
    if os.environ.get("FGC_DASHBOARD_ARTIFACTS"):
        shutil.copytree(rig.shots, os.environ["FGC_DASHBOARD_ARTIFACTS"], dirs_exist_ok=True)
