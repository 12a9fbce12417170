"""One site for the whole of tests/fleet/site_dashboard (tests/fleet's session site), two simulated rigs with
their uplink and their bridge through toxiproxy, and the site dashboard in this process on a free port.

Accounts: `alice` may steer rig1 only, `ops` every rig; both have their own broker user on the
central broker, whose ACL the dashboard's config rewrote (fgc_site.central_broker)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from site_dashboard.config import SiteDashboardSettings, operator_user
from tests.harness.broker import REPO, free_port
from tests.harness.wait import wait_until

RIGS = ("rig1", "rig2")
ACCOUNTS = [{"name": "alice", "rigs": ["rig1"]}, {"name": "ops", "rigs": ["*"]}]


@dataclass
class SiteWithRigs:
    site: object
    rigs: dict
    toxi: object
    dash: object
    url: str

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30, **kw)

    def password(self, account: str) -> str:
        return self.dash.passwords[account]

    def login(self, account: str) -> tuple[httpx.Client, str]:
        c = self.client(headers={"Origin": self.url})
        r = c.post("/api/login", json={"account": account, "password": self.password(account)})
        r.raise_for_status()
        return c, r.json()["csrf"]


@pytest.fixture(scope="package")
def fleet_site(site, fleet_cameras, tmp_path_factory):
    from site_dashboard.service import SiteDashboard
    from tests.fleet.rig import FleetRig
    from tests.fleet.toxiproxy import Toxiproxy, toxiproxy_binary

    if toxiproxy_binary() is None:
        pytest.skip("toxiproxy-server not installed (deploy/scripts/setup-site.sh)")
    tmp = tmp_path_factory.mktemp("site-dashboard")
    settings = SiteDashboardSettings(port=free_port(), operators=ACCOUNTS, offline_after_s=4.0, control_timeout_s=15.0)
    site.broker.operators.update(
        {operator_user(a.name): [("+" if r == "*" else r) for r in a.rigs] for a in settings.operators}
    )
    site.broker.reload()
    toxi = Toxiproxy(tmp / "toxiproxy")
    rigs = {}
    dash = None
    try:
        for i, name in enumerate(RIGS):
            rigs[name] = FleetRig(tmp / name, fleet_cameras[i], site, toxi, name, bridge=True)
        for r in rigs.values():
            r.start()
        dash = SiteDashboard(site.settings, settings)
        dash.start()
        url = f"http://127.0.0.1:{dash.port}"
        env = SiteWithRigs(site, rigs, toxi, dash, url)
        for r in rigs.values():
            r.wait_captures(3, timeout=180)

        def shipped() -> bool:
            rows = {x["rig"]: x for x in httpx.get(f"{url}/api/fleet", timeout=30).json()["rigs"]}
            return all(rows.get(n, {}).get("online") and rows[n].get("last_capture_id") for n in RIGS)

        wait_until(shipped, 180, "both rigs online at the site dashboard with a capture", interval=1.0)
        yield env
    finally:
        if dash is not None:
            dash.stop()
        for r in rigs.values():
            r.stop()
        toxi.stop()


def shots_dir() -> Path:
    return REPO / "docs"
