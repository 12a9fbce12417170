"""Chromium (Debian's /usr/bin/chromium through Playwright) against the site dashboard of two simulated
rigs: every rig listed and live; rig2's links cut (toxiproxy) show it offline with how long, then back
online; captures of both rigs browsable with their images; an operator of rig1 points rig1 (its motor
moves) and has no way to steer rig2 in the page. Screenshots at desktop and phone width go to the
module's tmp dir (and to $FGC_SITE_DASHBOARD_SCREENSHOTS, e.g. docs/, when set)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests.dashboard.test_browser import DESKTOP, PHONE
from tests.harness.chromium import CHROMIUM, chromium
from tests.harness.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]


@pytest.fixture(scope="module")
def browser(fleet_site):
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed (apt-get install chromium; make setup does it)")
    with chromium() as b:
        yield b


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("site-dashboard-shots")
    yield d
    target = os.environ.get("FGC_SITE_DASHBOARD_SCREENSHOTS")
    if target:
        for png in d.glob("*.png"):
            shutil.copy(png, Path(target) / png.name)


@pytest.fixture
def page(browser):
    ctx = browser.new_context(viewport=DESKTOP)
    pg = ctx.new_page()
    pg.set_default_timeout(30_000)
    yield pg
    ctx.close()


def row_text(page, rig: str) -> str:
    loc = page.locator(f'#fleet tbody tr[data-rig="{rig}"]')
    return loc.inner_text() if loc.count() else ""


def test_every_rig_is_listed_live_and_a_cut_rig_goes_offline_and_comes_back(fleet_site, page, shots):
    page.goto(fleet_site.url + "/")
    page.wait_for_selector("#live-dot.on")  # the stream is up
    for rig in ("rig1", "rig2"):
        wait_until(
            lambda rig=rig: "online" in row_text(page, rig) and "offline" not in row_text(page, rig),
            60,
            f"{rig} online on the fleet page",
        )
    # function form: an expression string would be eval'd in the page, which its CSP forbids
    page.wait_for_function(
        "() => document.querySelectorAll('#fleet td.last img').length >= 2 && "
        "[...document.querySelectorAll('#fleet td.last img')].every(i => i.complete && i.naturalWidth > 0)"
    )
    page.screenshot(path=str(shots / "site-dashboard.png"), full_page=True)
    rig2 = fleet_site.rigs["rig2"]
    rig2.link(False)
    try:
        wait_until(lambda: "offline" in row_text(page, "rig2"), 60, "rig2 offline on the fleet page")
        assert "online" in row_text(page, "rig1")
        page.screenshot(path=str(shots / "site-dashboard-offline.png"), full_page=True)
    finally:
        rig2.link(True)
    wait_until(lambda: "offline" not in row_text(page, "rig2"), 120, "rig2 back online on the fleet page")
    # sorting and filtering in the page
    page.fill("#filter-q", "rig2")
    wait_until(lambda: page.locator("#fleet tbody tr").count() == 1, 10, "the filter to leave rig2")
    page.fill("#filter-q", "")
    page.click('#fleet th a[data-sort="rig"]')
    wait_until(
        lambda: page.locator("#fleet tbody tr").first.get_attribute("data-rig") == "rig2", 10, "rig order reversed"
    )
    phone = page.context.browser.new_context(viewport=PHONE).new_page()
    phone.goto(fleet_site.url + "/")
    phone.wait_for_selector("#live-dot.on")
    phone.screenshot(path=str(shots / "site-dashboard-phone.png"), full_page=True)
    phone.context.close()


def test_captures_of_both_rigs_are_browsable_with_their_images(fleet_site, page, shots):
    page.goto(fleet_site.url + "/captures?since=-1h")
    for rig in ("rig1", "rig2"):
        assert page.locator(f'#capture-list tr[data-rig="{rig}"]').count() > 0, rig
    page.wait_for_function(
        "() => [...document.querySelectorAll('#capture-list img')].some(i => i.complete && i.naturalWidth > 0)"
    )
    page.select_option("#pick-rig", "rig2")
    page.click("form.filters button[type=submit]")
    page.wait_for_selector("#captures-summary")
    rigs = {
        page.locator("#capture-list tbody tr").nth(i).get_attribute("data-rig")
        for i in range(page.locator("#capture-list tbody tr").count())
    }
    assert rigs == {"rig2"}
    page.locator("#capture-list tbody tr a[href^='/captures/rig2/']").first.click()
    page.wait_for_function(
        "() => [...document.querySelectorAll('img.full')].length > 0 && "
        "[...document.querySelectorAll('img.full')].every(i => i.complete && i.naturalWidth > 0)",
        timeout=60_000,
    )
    page.screenshot(path=str(shots / "site-dashboard-capture.png"), full_page=True)
    page.goto(fleet_site.url + "/coverage")
    assert page.locator(".rig-mosaic").count() >= 2
    page.goto(fleet_site.url + "/rigs/rig1?span=1h")
    assert page.locator("svg.plot").count() >= 4


def test_an_operator_of_rig1_points_rig1_and_cannot_steer_rig2(fleet_site, page, shots):
    rig1 = fleet_site.rigs["rig1"]
    page.goto(fleet_site.url + "/login?next=/")
    page.fill("#account", "alice")
    page.fill("#password", fleet_site.password("alice"))
    page.click("#login-form button[type=submit]")
    page.wait_for_selector("#who")
    page.wait_for_selector('#fleet tr[data-rig="rig1"] input.choose')
    assert page.locator('#fleet tr[data-rig="rig2"] input.choose').count() == 0  # viewer of rig2
    page.check('#fleet tr[data-rig="rig1"] input.choose')
    page.fill("#controls input[name=heading]", "8")
    page.click('#controls button[data-action="point"]')
    page.wait_for_selector('#answers tr[data-rig="rig1"].st-accepted')

    def at_heading() -> bool:
        t = rig1.probe.of_type("fgc.motor.telemetry.v1")
        return bool(t) and abs(t[-1].data["yaw"]["degrees"] - 8.0) < 0.5

    wait_until(at_heading, 60, "rig1's motor at yaw 8°")
    page.screenshot(path=str(shots / "site-dashboard-control.png"), full_page=True)
    page.goto(fleet_site.url + "/rigs/rig2")
    page.wait_for_selector("#viewer-only")
    assert page.locator("#controls").count() == 0
    page.goto(fleet_site.url + "/rigs/rig1")
    page.click('#controls button[data-action="scan"]')
    page.wait_for_selector('#answers tr[data-rig="rig1"].st-accepted')
