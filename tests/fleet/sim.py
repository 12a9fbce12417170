"""`make fleet-sim RIGS=N`: the site (config/site.toml's ports, data in run/fleet/site) and N simulated
rigs, each its own broker port, fake cameras on its own 127.0.<FGC_TEST_NET>.x addresses, data dirs and
credentials, every uplink link and bridge through toxiproxy, and the site dashboard; prints each rig's
uplink state until Ctrl-C.

    python -m tests.fleet.sim --rigs 3          # then, in another terminal, e.g. cut rig2's link:
    .venv/bin/toxiproxy-cli -h 127.0.0.1:<port printed> toggle rig2-pg
"""

from __future__ import annotations

import argparse
import shutil
import signal
import threading
from pathlib import Path

from fgc_site.config import load_site
from fgc_site.site import Site
from site_dashboard.config import load_dashboard, operator_user
from site_dashboard.service import SiteDashboard
from tests.harness.broker import REPO
from tests.harness.fake_cameras import start_fake_cameras

from .rig import FleetRig
from .toxiproxy import Toxiproxy


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="make fleet-sim")
    ap.add_argument("--rigs", type=int, default=2)
    ap.add_argument("--cameras", type=int, default=2, help="fake cameras a rig")
    ap.add_argument("--site-config", default=str(REPO / "config" / "site.toml"))
    ap.add_argument("--dir", default=str(REPO / "run" / "fleet"))
    args = ap.parse_args(argv)
    root = Path(args.dir).absolute()
    root.mkdir(parents=True, exist_ok=True)
    root.chmod(0o755)
    settings = load_site(args.site_config).model_copy(update={"dir": str(root / "site")})
    dash_settings = load_dashboard(args.site_config)
    site = Site(settings, operators={operator_user(a.name): a.rigs for a in dash_settings.operators})
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    site.start()
    toxi = Toxiproxy(root / "toxiproxy")
    rigs, cams = [], []
    dash = None
    try:
        for i in range(args.rigs):
            name = f"rig{i + 1}"
            c = start_fake_cameras(args.cameras, first=100 + 10 * i, serial_prefix=f"{name}-", logdir=root / "cameras")
            cams.append(c)
            shutil.rmtree(root / name, ignore_errors=True)
            r = FleetRig(root / name, list(c), site, toxi, name, bridge=True)
            rigs.append(r)
            r.start()
            print(f"{name}: broker 127.0.0.1:{r.broker.port}, cameras {[x.host for x in c]}, logs {r.workdir / 'logs'}")
        dash = SiteDashboard(settings, dash_settings)
        dash.start()
        print(f"site dashboard http://{dash_settings.host}:{dash.port}/ (passwords in {dash.password_dir})")
        print(f"toxiproxy API 127.0.0.1:{toxi.port} (proxies {', '.join(toxi.proxies)}); Ctrl-C stops")
        while not done.wait(10):
            for r in rigs:
                states = r.probe.of_type("fgc.uplink.state.v1") if r.probe else []
                if states:
                    d = states[-1].data
                    print(f"{r.rig}: links {d['links']} lag {d['lag']} shipped {d['shipped']}")
    finally:
        if dash is not None:
            dash.stop()
        for r in rigs:
            r.stop()
        for c in cams:
            c.stop_all()
        toxi.stop()
        site.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
