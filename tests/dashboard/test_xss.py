"""No script through the bus: text that reaches the dashboard from any publisher — error messages and
their quoted input, camera vendor/model/serial strings, service versions, stored paths, the topic of
a rejected message — is planted through a real Mosquitto (some before the dashboard starts, so it
comes back from the recorder's store, some live), and every page is opened in headless Debian
Chromium: no planted script runs, no handler fires, no dialog opens, and the text shows literally.
A retained copy of an error (a type never retained) is refused like every consumer refuses it."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from fgc_common.clock import unix_ms
from fgc_common.schemas import store
from tests.dashboard.conftest import write_config
from tests.dashboard.events import Sequence
from tests.harness.broker import Broker, free_port
from tests.harness.bus_probe import Probe
from tests.harness.chromium import CHROMIUM, chromium
from tests.harness.stack import Stack
from tests.harness.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

CAPTURE = "xss-cap"


def payload(tag: str) -> str:
    """Markup that records `tag` in window.__xss (and opens a dialog) if it ever runs; under 128 characters."""
    return f"</script><script>__xss.push('{tag}');alert(1)</script><img src=x onerror=__xss.push('{tag}')>"


def short(tag: str) -> str:  # for the fields of 64 characters
    return f"</script><img src=x onerror=__xss.push('{tag}')>"


def valid(env: dict) -> dict:
    """The planted envelope is still schema-valid: what the dashboard shows, not what it refuses."""
    store().validate_event(env)
    return env


@dataclass
class Planted:
    url: str
    probe: Probe
    texts: dict[str, str]  # where -> the text that must show literally
    retained_error: str


def _plant_history(seq: Sequence, out: str) -> dict[str, str]:
    """Before the dashboard starts: a capture whose stored path and error carry markup (its trace
    and the overview's error list come from the store)."""
    seq.capture(CAPTURE, 10.0, 0.0, ["cam0"], grid_index=0, output_dir=out)
    stored = seq.events[-1][1]
    stored["data"]["path"] = f"{out}/cam0/{payload('stored-path')}.jxl"
    valid(stored)
    seq.after(50).error("camera_service", "camera.timeout", payload("seeded-error"), capture_id=CAPTURE)
    return {"seeded error": payload("seeded-error"), "stored path": stored["data"]["path"]}


def _plant_live(probe: Probe, seq: Sequence) -> dict[str, str]:
    texts = {}
    cam = seq.camera("cam0", True)
    cam["data"].update(
        vendor=payload("vendor"),
        model=payload("model"),
        serial=short("serial"),
        address=short("address"),
        settings={payload("settings-key"): payload("settings-value")},
    )
    valid(cam)
    texts["model"], texts["serial"], texts["address"] = (
        cam["data"]["model"],
        cam["data"]["serial"],
        cam["data"]["address"],
    )
    lost = seq.camera("cam1", False, reason=payload("camera-reason"))
    texts["camera reason"] = lost["data"]["reason"]
    svc = seq.status("encoder_worker", "offline", reason=payload("service-reason"), retained=True)
    svc["data"]["version"] = short("version")
    valid(svc)
    texts["service reason"], texts["version"] = svc["data"]["reason"], svc["data"]["version"]
    err = seq.after(10).error("scheduler", "input.invalid_data", payload("live-error"))
    err["data"].update(input=payload("error-input"), topic="fgc/rig1/control/set")
    valid(err)
    texts["live error"] = err["data"]["message"]
    for topic, env, retained, _ in seq.events:
        probe.send_raw(topic, json.dumps(env), retain=retained)
    # an invalid message on a topic whose label segment is markup: the topic is shown as rejected
    bad_topic = f"fgc/rig1/camera/{short('topic')}/status"
    probe.send_raw(bad_topic, b"{not json")
    texts["rejected topic"] = bad_topic
    return texts


@pytest.fixture(scope="module")
def planted(tmp_path_factory) -> Iterator[Planted]:
    if not Path(CHROMIUM).exists():
        pytest.fail("Debian's chromium is not installed (make setup installs it)")
    tmp = tmp_path_factory.mktemp("xss")
    broker = Broker(tmp / "mosquitto").start()
    probe = Probe(broker.host, broker.port, client_id="fgc-test-xss-probe")
    port = free_port()
    cfg = write_config(tmp, broker, dashboard={"port": port, "stream_period_s": 0.3})
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("FGC_CONFIG", None)
    stack = Stack(cfg, tmp / "logs", env)
    try:
        # a retained copy of an error, planted before anyone listens: every consumer gets it as retained
        # (a live subscriber would get a live copy, which is just an error) and must refuse it
        retained_error = payload("retained-error")
        stale = Sequence(start_ms=unix_ms() - 120_000).error("scheduler", "input.invalid_data", retained_error)
        probe.send_raw("fgc/rig1/error", json.dumps(stale), retain=True)
        stack.start("recorder")
        probe.wait_type("fgc.service.status.v1", timeout=20, where=lambda m: m.topic.endswith("/recorder/status"))
        seq = Sequence(start_ms=unix_ms() - 60_000)
        texts = _plant_history(seq, str(tmp / "data"))
        for topic, e, retained, _ in seq.events:
            probe.send_raw(topic, json.dumps(e), retain=retained)
        # the store has them before the dashboard starts: its seed (not the bus) brings them
        from recorder import query

        def stored() -> bool:
            try:
                conn = query.connect(tmp / "run" / "events.sqlite")
            except query.QueryError:
                return False
            try:
                return query.count_events(conn, types=["fgc.error.v1"]) >= 1
            finally:
                conn.close()

        wait_until(stored, 30, "the recorder to store the planted history")
        stack.start("dashboard", command=[sys.executable, "-m", "dashboard", "--config", str(cfg)])
        url = f"http://127.0.0.1:{port}"

        def up() -> bool:
            try:
                return httpx.get(url + "/healthz", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        wait_until(up, 30, f"the dashboard at {url}; log:\n{stack.log('dashboard')[-2000:]}")
        live = Sequence(start_ms=unix_ms())
        texts.update(_plant_live(probe, live))

        def arrived() -> bool:
            s = httpx.get(url + "/api/state", timeout=5).json()
            cams = {c["label"]: c for c in s["cameras"]}
            return (
                cams.get("cam0", {}).get("model") == texts["model"]
                and any(e.get("message") == texts["live error"] for e in s["errors"])
                and s["rejected"]["count"] >= 1  # the markup topic
            )

        wait_until(arrived, 30, "the planted events in the dashboard's state")
        yield Planted(url, probe, texts, retained_error)
    finally:
        probe.client.publish("fgc/rig1/error", b"", qos=1, retain=True).wait_for_publish(5)
        stack.stop_all()
        probe.close()
        broker.stop()


@pytest.fixture(scope="module")
def browser(planted):
    with chromium() as b:
        yield b


WATCH = """
window.__xss = [];
window.__csp = [];
document.addEventListener('securitypolicyviolation', (e) => window.__csp.push(e.violatedDirective));
"""


@dataclass
class Watched:
    page: object
    dialogs: list


@pytest.fixture
def watched(browser) -> Iterator[Watched]:
    ctx = browser.new_context(viewport={"width": 1280, "height": 1000})
    ctx.add_init_script(WATCH)
    page = ctx.new_page()
    page.set_default_timeout(30_000)
    dialogs: list = []

    def on_dialog(d) -> None:
        dialogs.append(d.message)
        d.dismiss()

    page.on("dialog", on_dialog)
    yield Watched(page, dialogs)
    ctx.close()


def _nothing_ran(w: Watched, where: str) -> None:
    ran = w.page.evaluate("() => window.__xss")
    assert ran == [] and w.dialogs == [], f"{where}: planted script ran: {ran} {w.dialogs}"


def test_the_overview_shows_every_planted_text_literally_and_runs_none(planted, watched):
    page = watched.page
    page.goto(planted.url + "/")
    # a live snapshot rendered (or a planted script ran, which the next line reports)
    page.wait_for_function("() => window.__xss.length || document.querySelector('#live-dot').classList.contains('on')")
    _nothing_ran(watched, "/")
    page.wait_for_selector('.camera[data-label="cam0"]')
    errors = page.text_content("#errors")
    assert planted.texts["live error"] in errors and planted.texts["seeded error"] in errors
    cam0 = page.text_content('.camera[data-label="cam0"]')
    for key in ("model", "serial", "address"):
        assert planted.texts[key] in cam0, key
    settings = page.text_content('.camera[data-label="cam0"] ul.settings')  # inside a closed <details>
    assert payload("settings-key") in settings and payload("settings-value") in settings
    assert planted.texts["camera reason"] in page.text_content('.camera[data-label="cam1"]')
    services = page.text_content("#services")
    assert planted.texts["service reason"] in services and planted.texts["version"] in services
    assert planted.texts["rejected topic"] in page.text_content("#rejected")
    assert page.locator("img[src='x'], svg[onload]").count() == 0  # no element was made from the markup
    _nothing_ran(watched, "/")
    assert page.evaluate("() => window.__csp") == []  # not even an attempt the CSP had to stop


@pytest.mark.parametrize(
    "path",
    ["/coverage", "/captures", f"/captures/{CAPTURE}", f"/trace/{CAPTURE}", "/tail", "/controls", "/login"],
)
def test_no_other_page_runs_planted_markup(planted, watched, path):
    page = watched.page
    page.goto(planted.url + path)
    if path == f"/trace/{CAPTURE}":
        trace = page.text_content("#trace")
        assert planted.texts["seeded error"] in trace and planted.texts["stored path"] in trace
    if path == "/tail":  # the live tail, fed by the stream: a fresh error with markup arrives
        seq = Sequence(start_ms=unix_ms())
        env = seq.error("scheduler", "input.invalid_data", payload("tail-error"))
        planted.probe.send_raw("fgc/rig1/error", json.dumps(env))
        page.wait_for_function("() => document.querySelector('#tail').textContent.includes(\"push('tail-error')\")")
    assert page.locator("img[src='x'], svg[onload]").count() == 0
    _nothing_ran(watched, path)
    assert page.evaluate("() => window.__csp") == []


def test_a_login_link_cannot_carry_markup_or_send_the_browser_elsewhere(planted, watched):
    page = watched.page
    page.goto(planted.url + "/login?next=" + httpx.QueryParams({"n": payload("next")})["n"])
    assert page.get_attribute("#login-form", "data-next") == "/"  # not a path of this site: home
    _nothing_ran(watched, "/login?next=…")


def test_the_csp_stops_an_inline_script_even_if_one_got_in(planted, watched):
    """The second wall: were markup ever inserted, the policy refuses inline script and handlers."""
    page = watched.page
    page.goto(planted.url + "/controls")
    page.evaluate(
        "() => { const d = document.createElement('div');"
        " d.innerHTML = `<img src=x onerror=\"window.__xss.push('inserted')\">`; document.body.append(d); }"
    )
    page.wait_for_function("() => window.__csp.length > 0")  # the handler was refused, and reported
    assert page.evaluate("() => window.__xss") == []


def test_a_retained_error_copy_is_refused_not_shown(planted):
    s = httpx.get(planted.url + "/api/state", timeout=5).json()
    assert all(e.get("message") != planted.retained_error for e in s["errors"])
    assert s["rejected"]["count"] >= 2  # the markup topic and the retained error copy
    headers = httpx.get(planted.url + "/").headers
    assert "script-src 'self'" in headers["content-security-policy"]
    assert "unsafe-inline" not in headers["content-security-policy"]
