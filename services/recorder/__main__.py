"""`python -m recorder --config config/sim.toml`: run the event recorder."""

from __future__ import annotations

import sys

from fgc_common.service import run_service

from .service import Recorder
from .settings import RecorderSettings

if __name__ == "__main__":
    sys.exit(run_service("recorder", RecorderSettings, Recorder))
