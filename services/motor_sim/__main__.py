"""Entry point: python -m motor_sim --config config/sim.toml"""

import sys

from fgc_common.service import run_service

from .config import MotorSimSettings
from .service import build

if __name__ == "__main__":
    sys.exit(run_service("motor_sim", MotorSimSettings, build))
