"""Entry point: `python -m encoder_worker --config config/sim.toml`."""

import sys

from fgc_common.service import run_service

from .config import EncoderWorkerSettings
from .service import build


def main(argv: list[str] | None = None) -> int:
    return run_service("encoder_worker", EncoderWorkerSettings, build, argv)


if __name__ == "__main__":
    sys.exit(main())
