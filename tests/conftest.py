"""Shared fixtures: a real Mosquitto per test, an independent bus probe, rig config files."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

import pytest

from tests.fixtures.broker import REPO, Broker
from tests.fixtures.bus_probe import Probe

SIM_CONFIG = REPO / "config" / "sim.toml"

# the fleet's tests need the site's servers (deploy/scripts/setup-site.sh): `make test-fleet` runs them
collect_ignore = [] if os.environ.get("FGC_FLEET") else ["fleet"]


def _in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under CI=true a skip is a failure: CI runs as root with everything installed, so a test that
    would skip there (missing binary, package or privilege) points at a broken CI set-up."""
    outcome = yield
    report = outcome.get_result()
    if _in_ci() and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped under CI=true (CI must have everything this test needs): {reason}"


@pytest.fixture
def broker(tmp_path: Path):
    """A real Mosquitto on a free loopback port, with persistence in tmp_path."""
    b = Broker(tmp_path / "mosquitto").start()
    yield b
    b.stop()


@pytest.fixture
def probe(broker: Broker):
    """Records every message under fgc/#; see tests/fixtures/bus_probe.py. At teardown everything it
    saw, except what the test sent through it, must keep the contract (validate, registry topic,
    publisher and QoS)."""
    p = Probe(broker.host, broker.port)
    yield p
    p.close()
    bad = p.check()
    assert not bad, "messages seen on the bus that break the contract:\n" + "\n".join(bad[:20])


def _deep_merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def dump_toml(data: dict[str, Any]) -> str:
    """A small TOML writer for test configs (tables, arrays of tables, scalars, lists of scalars)."""
    import json

    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} to TOML")

    lines: list[str] = []

    def key(k: str) -> str:  # a key with dots (an event type) must be quoted, or TOML nests it
        return k if all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)

    def table(prefix: str, d: dict) -> None:
        plain = {
            k: v
            for k, v in d.items()
            if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))
        }
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{key(k)} = {scalar(v)}" for k, v in plain.items())
        lines.append("")
        for k, v in d.items():
            name = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                table(name, v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{name}]]")
                    lines.extend(f"{ik} = {scalar(iv)}" for ik, iv in item.items())
                    lines.append("")

    table("", data)
    return "\n".join(lines)


@pytest.fixture
def rig_config(tmp_path: Path, broker: Broker):
    """make_config(**tables) -> Path of a TOML copy of config/sim.toml pointed at the test broker,
    with run paths under tmp_path and the given tables deep-merged over it. [broker] credentials_dir is
    the test process's credentials, so every service logs in as its own user; a configured
    encoder-worker instance gets its user (encoder_worker_<instance>) on the test broker."""

    def make(name: str = "rig.toml", **overrides: Any) -> Path:
        with open(SIM_CONFIG, "rb") as f:
            cfg = tomllib.load(f)
        run = tmp_path / "run"
        run.mkdir(exist_ok=True)
        base = {
            "broker": broker.client_config(),
            "motor_sim": {"pty_link": str(run / "motor-sim.pty")},
            "motor_gateway": {"port": str(run / "motor-sim.pty")},
            "camera_service": {"spool_dir": str(run / "spool"), "schema_dir": str(REPO / "schemas")},
            "encoder_worker": {"spool_dir": str(run / "spool"), "output_dir": str(tmp_path / "data")},
            "recorder": {"db_path": str(run / "events.sqlite"), "output_dir": str(tmp_path / "data")},
        }
        cfg = _deep_merge(cfg, base)
        cfg = _deep_merge(cfg, overrides)
        broker.ensure_config_users(cfg)
        path = tmp_path / name
        path.write_text(dump_toml(cfg))
        return path

    return make


@pytest.fixture
def service_env():
    """Environment for service subprocesses: the venv's python, unbuffered output."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("FGC_CONFIG", None)
    return env


@pytest.fixture
def stack(tmp_path: Path, service_env):
    """stack_for(config_path) -> Stack; every process it started is stopped at teardown.
    Logs are in <tmp_path>/logs/<service>.log."""
    from tests.fixtures.stack import Stack

    stacks: list[Stack] = []

    def make(config: Path) -> Stack:
        s = Stack(config, tmp_path / "logs", service_env)
        stacks.append(s)
        return s

    yield make
    for s in stacks:
        s.stop_all()


@pytest.fixture
def fake_broker():
    """An in-memory broker for shell tests on the FakeBus (fgc_common.fakebus). At teardown every
    message a client published must validate, sit on its registry topic and carry the registry's
    QoS and retain flag (tests/fixtures/contract_check.py); input a test injected is exempt."""
    from fgc_common.fakebus import FakeBroker
    from tests.fixtures.fakes import check_everything_carried

    broker = FakeBroker()
    yield broker
    bad = check_everything_carried(broker)
    assert not bad, "messages that break the contract:\n" + "\n".join(bad)
