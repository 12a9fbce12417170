"""Entry point: `python -m scheduler --config config/sim.toml`."""

import sys

from fgc_common.service import run_service

from .config import SchedulerSettings
from .service import build


def main(argv: list[str] | None = None) -> int:
    return run_service("scheduler", SchedulerSettings, build, argv)


if __name__ == "__main__":
    sys.exit(main())
