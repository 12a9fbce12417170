"""Entry point: `python -m motor_gateway --config config/sim.toml`."""

import sys

from fgc_common.service import run_service

from .config import MotorGatewaySettings
from .service import build


def main(argv: list[str] | None = None) -> int:
    return run_service("motor_gateway", MotorGatewaySettings, build, argv)


if __name__ == "__main__":
    sys.exit(main())
