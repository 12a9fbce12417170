"""Entry point: python -m encoder_worker --config config/sim.toml"""

from fgc_common.service import run_service

from .config import EncoderWorkerSettings
from .worker import EncoderWorker

if __name__ == "__main__":
    raise SystemExit(run_service("encoder_worker", EncoderWorkerSettings, EncoderWorker))
