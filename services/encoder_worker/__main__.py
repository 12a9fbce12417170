"""Entry point: `python -m encoder_worker --config config/sim.toml`."""

import os
import sys

from fgc_common.config import ServiceConfig
from fgc_common.service import run_service

from .config import EncoderWorkerSettings
from .service import EncoderWorker, build


def _build_niced(cfg: ServiceConfig[EncoderWorkerSettings]) -> EncoderWorker:
    # Linux keeps a niceness per thread: set it on every thread there is now (numpy's BLAS pool starts
    # at import); paho's and libjxl's threads, started later, inherit it. Only ever lowered (raising it
    # back needs privileges a worker does not have).
    for task in os.listdir("/proc/self/task"):
        tid = int(task)
        if cfg.service.nice > os.getpriority(os.PRIO_PROCESS, tid):
            os.setpriority(os.PRIO_PROCESS, tid, cfg.service.nice)
    return build(cfg)


def main(argv: list[str] | None = None) -> int:
    return run_service("encoder_worker", EncoderWorkerSettings, _build_niced, argv)


if __name__ == "__main__":
    sys.exit(main())
