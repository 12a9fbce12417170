"""`make fleet-sim RIGS=N`: the site (config/site.toml's ports, data in run/fleet/site) and N simulated
rigs, each its own broker port, fake cameras on its own 127.0.<FGC_TEST_NET>.x addresses, data dirs and
credentials, every uplink link through toxiproxy; prints each rig's uplink state until Ctrl-C.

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
    site = Site(settings)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    site.start()
    toxi = Toxiproxy(root / "toxiproxy")
    rigs, cams = [], []
    try:
        for i in range(args.rigs):
            name = f"rig{i + 1}"
            c = start_fake_cameras(args.cameras, first=100 + 10 * i, serial_prefix=f"{name}-", logdir=root / "cameras")
            cams.append(c)
            shutil.rmtree(root / name, ignore_errors=True)
            r = FleetRig(root / name, list(c), site, toxi, name)
            rigs.append(r)
            r.start()
            print(f"{name}: broker 127.0.0.1:{r.broker.port}, cameras {[x.host for x in c]}, logs {r.workdir / 'logs'}")
        print(f"toxiproxy API 127.0.0.1:{toxi.port} (proxies {', '.join(toxi.proxies)}); Ctrl-C stops")
        while not done.wait(10):
            for r in rigs:
                states = r.probe.of_type("fgc.uplink.state.v1") if r.probe else []
                if states:
                    d = states[-1].data
                    print(f"{r.rig}: links {d['links']} lag {d['lag']} shipped {d['shipped']}")
    finally:
        for r in rigs:
            r.stop()
        for c in cams:
            c.stop_all()
        toxi.stop()
        site.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
