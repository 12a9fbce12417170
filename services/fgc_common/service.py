"""The two-phase life every Python service shares: load config, build, start(), wait for a signal, stop().

It also tells the supervisor the truth (fgc_common.liveness): READY/WATCHDOG/STOPPING and the
heartbeat file while the bus is connected and the main loop beats, and the exit code: 0 after an
orderly stop (SIGTERM/SIGINT), 2 for a configuration error, 1 for any other fatal error (an exception
out of build() or start(), a service calling pulse.fail(), a main loop silent for STALL_S).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Mapping
from typing import Protocol, TypeVar

from pydantic import BaseModel

from .config import ConfigError, ServiceConfig, load_config
from .liveness import STALL_S, Liveness, Pulse
from .logs import setup_logging

M = TypeVar("M", bound=BaseModel)

EXIT_OK, EXIT_FATAL, EXIT_CONFIG = 0, 1, 2


class Startable(Protocol):
    """What build() returns. A service with a main loop has `pulse` (beaten by that loop) and one
    with a bus has `bus`; either may be missing (motor_sim has no bus)."""

    def start(self) -> None: ...
    def stop(self) -> None: ...


def run_service(
    table: str,
    model: type[M],
    build: Callable[[ServiceConfig[M]], Startable],
    argv: list[str] | None = None,
    env: Mapping[str, str] | None = None,
) -> int:
    env = os.environ if env is None else env
    parser = argparse.ArgumentParser(prog=f"fgc-{table}")
    parser.add_argument("--config", help="rig TOML file (default $FGC_CONFIG or config/sim.toml)")
    args = parser.parse_args(argv)
    try:
        cfg = load_config(table, model, args.config)
    except ConfigError as exc:
        print(f"fgc-{table}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    setup_logging(cfg.logging.level, cfg.logging.format)
    log = logging.getLogger(f"fgc.{table}.main")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        service = build(cfg)
    except ConfigError as exc:  # a value only build() can judge (a path, a device)
        log.error("configuration error: %s", exc)
        return EXIT_CONFIG
    except Exception:
        log.exception("%s could not be built", table)
        return EXIT_FATAL
    pulse: Pulse | None = getattr(service, "pulse", None)  # None: no loop of its own to watch
    bus = getattr(service, "bus", None)
    liveness = Liveness.from_env(env, pulse, (lambda: True) if bus is None else bus.connected.is_set)
    try:
        service.start()
    except Exception:
        log.exception("%s failed to start", table)
        _stop(service, log)
        return EXIT_FATAL
    liveness.start()
    log.info("%s started (config %s, digest %s)", table, cfg.path, cfg.digest)
    code = EXIT_OK
    while not stop.wait(0.5):
        reason = _fatal(pulse)
        if reason:
            log.error("%s: fatal: %s; stopping", table, reason)
            code = EXIT_FATAL
            break
    log.info("%s stopping", table)
    liveness.stop()
    if not _stop(service, log):
        code = EXIT_FATAL
    log.info("%s stopped (exit %d)", table, code)
    return code


def _fatal(pulse: Pulse | None) -> str | None:
    if pulse is None:
        return None
    if pulse.failure is not None:
        return pulse.failure
    age = pulse.age()
    if age is not None and age > STALL_S:
        return f"main loop silent for {age:.0f} s"
    return None


def _stop(service: Startable, log: logging.Logger) -> bool:
    """stop() is bounded by the service's own join timeouts; an exception there is a fatal error."""
    try:
        service.stop()
    except Exception:
        log.exception("stop failed")
        return False
    return True
