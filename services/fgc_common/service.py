"""The two-phase life every Python service shares: load config, build, start(), wait for a signal, stop()."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Callable
from typing import Protocol, TypeVar

from pydantic import BaseModel

from .config import ConfigError, ServiceConfig, load_config
from .logs import setup_logging

M = TypeVar("M", bound=BaseModel)


class Startable(Protocol):
    def start(self) -> None: ...
    def stop(self) -> None: ...


def run_service(
    table: str, model: type[M], build: Callable[[ServiceConfig[M]], Startable], argv: list[str] | None = None
) -> int:
    parser = argparse.ArgumentParser(prog=f"fgc-{table}")
    parser.add_argument("--config", help="rig TOML file (default $FGC_CONFIG or config/sim.toml)")
    args = parser.parse_args(argv)
    try:
        cfg = load_config(table, model, args.config)
    except ConfigError as exc:
        print(f"fgc-{table}: {exc}", file=sys.stderr)
        return 2
    setup_logging(cfg.logging.level, cfg.logging.format)
    log = logging.getLogger(f"fgc.{table}.main")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    service = build(cfg)
    service.start()
    log.info("%s started (config %s, digest %s)", table, cfg.path, cfg.digest)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        log.info("%s stopping", table)
        service.stop()
    return 0
