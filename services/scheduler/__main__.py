"""Entry point: `python -m scheduler --config config/sim.toml`."""

import sys

from fgc_common.service import run_service

from .service import SchedulerService
from .settings import SchedulerSettings


def main(argv: list[str] | None = None) -> int:
    return run_service("scheduler", SchedulerSettings, SchedulerService, argv)


if __name__ == "__main__":
    sys.exit(main())
