"""`python -m site_dashboard --config config/site.toml`: the site dashboard until SIGTERM or Ctrl-C."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from fgc_common.config import ConfigError
from fgc_common.logs import setup_logging
from fgc_site.config import load_site, site_config_path

from .config import load_dashboard

log = logging.getLogger("fgc.site_dashboard.main")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m site_dashboard", description=__doc__)
    ap.add_argument("--config", default=None, help="site TOML (default $FGC_SITE_CONFIG or config/site.toml)")
    args = ap.parse_args(argv)
    setup_logging("INFO", "text")
    from .service import SiteDashboard

    try:
        path = site_config_path(args.config)
        dash = SiteDashboard(load_site(path), load_dashboard(path))
        dash.start()
    except (ConfigError, RuntimeError, ValueError) as exc:
        print(f"site_dashboard: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    done.wait()
    dash.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
