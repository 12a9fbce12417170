"""Shared fixtures: a real Mosquitto per test, an independent bus probe, rig config files, fake cameras.
The machinery behind them is the harness (tests/harness/); these are its pytest faces."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from tests.harness.broker import REPO, Broker
from tests.harness.bus_probe import Probe
from tests.harness.fake_cameras import start_fake_cameras
from tests.harness.rigconfig import deep_merge, dump_toml, load_sim
from tests.harness.workers import claim_net

# The heavy suites: each starts a whole rig (or a browser, or images) and keeps both cores busy for
# minutes. Under pytest-xdist (`make test`: --dist loadgroup) each suite is one group, run by one worker
# from start to end, so two of them never run at once and starve each other; the light tests share
# the other workers. Paths relative to tests/.
HEAVY_SUITES = {
    "faults/": "faults",
    "supervision/": "supervision",
    "compose/": "compose",
    "dashboard/test_browser.py": "browser",
    "e2e/": "e2e",
}

# the fleet's and the site dashboard's tests need the site's servers (deploy/scripts/setup-site.sh): `make test-fleet`
collect_ignore = [] if os.environ.get("FGC_FLEET") else ["fleet"]  # the site dashboard's tests are in tests/fleet too


def _in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


# A test that asks for one of these (directly or through another fixture) runs real processes: a
# broker, services, fake cameras. Every other test that is not marked `integration` or in a heavy suite
# is marked `fast` here (pure cores, FakeBus shells, schemas, the contract matrix): `make test-fast`.
REAL_PARTS = frozenset({"broker", "probe", "rig_config", "stack", "fake_cameras"})


NOT_FAST = ("fuzz/",)  # property tests of every handler: minutes of CPU (make fuzz runs them long)


def is_fast(item) -> bool:
    rel = Path(str(item.path)).relative_to(Path(__file__).parent).as_posix()
    return (
        heavy_suite(item) is None
        and not rel.startswith(NOT_FAST)
        and item.get_closest_marker("integration") is None
        and not REAL_PARTS & set(getattr(item, "fixturenames", ()))
    )


def pytest_configure(config):
    claim_net()  # this worker's fake-camera net (tests/harness/workers.py); the base without xdist


def heavy_suite(item) -> str | None:
    rel = Path(str(item.path)).relative_to(Path(__file__).parent).as_posix()
    return next((group for prefix, group in HEAVY_SUITES.items() if rel.startswith(prefix)), None)


def shares_a_module_fixture(item) -> bool:
    """True when the test uses a module-scoped fixture of ours (a dashboard stack, a built image set): its
    module then runs on one worker, so that the fixture is set up once, not once per worker."""
    info = getattr(item, "_fixtureinfo", None)
    defs = info.name2fixturedefs.values() if info else ()
    return any(d.scope in ("module", "package", "class") and d.baseid for ds in defs for d in ds)


def pytest_collection_modifyitems(config, items):
    for item in items:
        group = heavy_suite(item) or (item.module.__name__ if shares_a_module_fixture(item) else None)
        if group:
            item.add_marker(pytest.mark.xdist_group(group))
        if is_fast(item):
            item.add_marker(pytest.mark.fast)


LOG_TAIL_LINES = 40


def attach_log_tails(item, report) -> None:
    """A failed test's report carries the last lines of every log its processes wrote under
    <tmp_path>/logs, so a failure on a CI machine says what the services and cameras said."""
    tmp_path = getattr(item, "funcargs", {}).get("tmp_path")
    if tmp_path is None:
        return
    for log in sorted((Path(tmp_path) / "logs").glob("*.log")):
        try:
            lines = log.read_text(errors="replace").splitlines()
        except OSError:
            continue
        if lines:
            report.sections.append((f"{report.when}: tail of {log.name}", "\n".join(lines[-LOG_TAIL_LINES:])))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under CI=true a skip is a failure: CI runs as root with everything installed, so a test that
    would skip there (missing binary, package or privilege) points at a broken CI set-up."""
    outcome = yield
    report = outcome.get_result()
    if report.failed:
        attach_log_tails(item, report)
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
    """Records every message under fgc/#; see tests/harness/bus_probe.py. At teardown everything it
    saw, except what the test sent through it, must keep the contract (validate, registry topic,
    publisher and QoS)."""
    p = Probe(broker.host, broker.port)
    yield p
    p.close()
    bad = p.check()
    assert not bad, "messages seen on the bus that break the contract:\n" + "\n".join(bad[:20])


@pytest.fixture
def rig_config(tmp_path: Path, broker: Broker):
    """make_config(**tables) -> Path of a TOML copy of config/sim.toml pointed at the test broker,
    with run paths under tmp_path and the given tables deep-merged over it. [broker] credentials_dir is
    the test process's credentials, so every service logs in as its own user; a configured
    encoder-worker instance gets its user (encoder_worker_<instance>) on the test broker."""

    def make(name: str = "rig.toml", **overrides: Any) -> Path:
        cfg = load_sim()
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
        cfg = deep_merge(deep_merge(cfg, base), overrides)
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
    from tests.harness.stack import Stack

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
    """An in-memory broker for shell tests on the FakeBus (fgc_testing.fakebus). At teardown every
    message a client published must validate, sit on its registry topic and carry the registry's
    QoS and retain flag (tests/harness/contract_check.py); input a test injected is exempt."""
    from fgc_testing.fakebus import FakeBroker
    from tests.harness.fakes import check_everything_carried

    broker = FakeBroker()
    yield broker
    bad = check_everything_carried(broker)
    assert not bad, "messages that break the contract:\n" + "\n".join(bad)


@pytest.fixture
def fake_cameras(tmp_path: Path):
    """fake_cameras(n=4, first=1, serial_prefix="FGC-SIM-", loss_per_thousand=0) -> FakeCameras
    (tests/harness/fake_cameras.py); every camera started is stopped at teardown. Logs:
    <tmp_path>/logs/fake-camera-<i>.log."""
    started = []

    def make(n: int = 4, first: int = 1, serial_prefix: str = "FGC-SIM-", loss_per_thousand: int = 0):
        cams = start_fake_cameras(n, first, serial_prefix, loss_per_thousand, tmp_path / "logs")
        started.append(cams)
        return cams

    yield make
    for cams in started:
        cams.stop_all()
