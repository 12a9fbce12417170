"""Entry point: `python -m dashboard --config config/sim.toml`."""

import sys

from fgc_common.service import run_service

from .config import DashboardSettings
from .service import build


def main(argv: list[str] | None = None) -> int:
    return run_service("dashboard", DashboardSettings, build, argv)


if __name__ == "__main__":
    sys.exit(main())
