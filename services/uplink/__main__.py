"""Entry point: `python -m uplink --config <rig.toml>` (a rig with an [uplink] table; docs/fleet.md)."""

import sys

from fgc_common.service import run_service

from .config import UplinkSettings
from .service import build


def main(argv: list[str] | None = None) -> int:
    return run_service("uplink", UplinkSettings, build, argv)


if __name__ == "__main__":
    sys.exit(main())
