"""Every Python service tells its supervisor the truth: exit 0 after SIGTERM (with the broker up and
with it down), 2 for a configuration error, 1 for a fatal error; shutdown is bounded.

The bound on the exit is a hang check (a stop that never ends), not a timing assertion."""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from fgc_common import registry
from fgc_common import service as service_mod
from fgc_common.config import Section
from fgc_common.liveness import Pulse
from fgc_common.service import run_service
from tests.harness.broker import free_port
from tests.supervision.rig import wait_until

pytestmark = [pytest.mark.integration]

# the roster's Python programs; the dashboard has its own exit tests (tests/dashboard)
PYTHON_SERVICES = tuple(s.name for s in registry.SERVICES if s.language == "python" and s.name != "dashboard")
HANG_S = 60  # far beyond any bounded stop: only a hang fails this


def own_tables(name: str, tmp_path: Path) -> dict[str, object]:
    """The tables a program needs beyond config/sim.toml: the uplink runs only for a rig with an [uplink]
    table; here one whose site is not there (its links keep failing and backing off)."""
    if name != "uplink":
        return {}
    nowhere = free_port()
    return {
        "uplink": {
            "postgres": {"host": "127.0.0.1", "port": nowhere},
            "s3": {"endpoint": f"https://127.0.0.1:{nowhere}"},
            "retry_initial_s": 0.2,
            "state_path": str(tmp_path / "uplink.sqlite"),
        }
    }


def started(stack, name: str) -> bool:
    return f"{name} started (config" in stack.log(name)


def sigterm_and_wait(stack, name: str) -> int:
    proc = stack.procs[name]
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(HANG_S)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{name} still running {HANG_S}s after SIGTERM:\n{stack.log(name)[-2000:]}") from None


@pytest.mark.parametrize("name", PYTHON_SERVICES)
def test_sigterm_exits_0_with_the_broker_up(name, tmp_path, rig_config, stack, probe):
    s = stack(rig_config(**own_tables(name, tmp_path)))
    s.start(name)
    wait_until(lambda: started(s, name), 60, f"{name} started")
    if name != "motor_sim":  # the only one without a bus
        probe.wait_type(
            "fgc.service.status.v1",
            timeout=30,
            where=lambda m: m.topic.startswith(f"fgc/rig1/{name}") and m.data["state"] == "online",
        )
    assert sigterm_and_wait(s, name) == 0, s.log(name)
    log = s.log(name)
    assert f"{name} stopped (exit 0)" in log
    assert " ERROR " not in log and "Traceback" not in log, log


@pytest.mark.parametrize("name", PYTHON_SERVICES)
def test_sigterm_exits_0_with_the_broker_down(name, tmp_path, stack, rig_config):
    cfg = rig_config(broker={"port": free_port()}, **own_tables(name, tmp_path))  # nothing listens there
    s = stack(cfg)
    s.start(name)
    wait_until(lambda: started(s, name), 60, f"{name} started")
    assert sigterm_and_wait(s, name) == 0, s.log(name)
    assert f"{name} stopped (exit 0)" in s.log(name)


def test_a_configuration_error_exits_2(rig_config, stack):
    s = stack(rig_config(scheduler={"interval_s": "soon"}))
    proc = s.start("scheduler")
    assert proc.wait(HANG_S) == 2
    assert "[scheduler] interval_s" in s.log("scheduler")


def test_an_exception_out_of_start_exits_1(rig_config, stack, tmp_path):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the database directory should be")
    s = stack(rig_config(recorder={"db_path": str(blocker / "events.sqlite")}))
    proc = s.start("recorder")
    assert proc.wait(HANG_S) == 1
    assert "recorder failed to start" in s.log("recorder")


# ---- run_service itself, in-process, with a service that is only a loop ------------------------


class NothingSettings(Section):
    pass


class LoopOnly:
    def __init__(self, *, fail_after_start: str | None = None, raise_in_start: bool = False, beat: bool = True):
        self.pulse = Pulse()
        self.fail_after_start = fail_after_start
        self.raise_in_start = raise_in_start
        self.beat = beat
        self.stopped = False

    def start(self) -> None:
        if self.raise_in_start:
            raise RuntimeError("no such device")
        if self.beat:
            self.pulse.beat()
        if self.fail_after_start:
            self.pulse.fail(self.fail_after_start)

    def stop(self) -> None:
        self.stopped = True


@pytest.fixture
def nothing_config(tmp_path: Path):
    """A rig file with an empty [nothing] table; run_service's signal handlers and logging set-up are
    undone afterwards, so the rest of the session keeps pytest's own."""
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    root = logging.getLogger()
    saved_handlers, saved_level = list(root.handlers), root.level
    path = tmp_path / "rig.toml"
    path.write_text('[rig]\nname = "rig1"\n\n[nothing]\n')
    yield path
    for sig, handler in handlers.items():
        signal.signal(sig, handler)
    root.handlers[:] = saved_handlers
    root.setLevel(saved_level)


def test_a_service_reporting_fatal_is_stopped_and_exits_1(nothing_config):
    svc = LoopOnly(fail_after_start="the serial port vanished for good")
    assert run_service("nothing", NothingSettings, lambda cfg: svc, ["--config", str(nothing_config)], env={}) == 1
    assert svc.stopped


def test_an_exception_in_start_exits_1_and_stops_what_started(nothing_config):
    svc = LoopOnly(raise_in_start=True)
    assert run_service("nothing", NothingSettings, lambda cfg: svc, ["--config", str(nothing_config)], env={}) == 1
    assert svc.stopped


def test_a_main_loop_that_stops_beating_is_fatal(nothing_config, monkeypatch):
    monkeypatch.setattr(service_mod, "STALL_S", 0.2)
    svc = LoopOnly()  # beats once in start(), then never again: a dead loop thread
    assert run_service("nothing", NothingSettings, lambda cfg: svc, ["--config", str(nothing_config)], env={}) == 1
    assert svc.stopped


def test_a_missing_config_file_exits_2(tmp_path):
    code = subprocess.run(
        [sys.executable, "-m", "scheduler", "--config", str(tmp_path / "nope.toml")], capture_output=True, text=True
    )
    assert code.returncode == 2 and "config file not found" in code.stderr


def health(path: Path, max_age: float) -> int:
    cmd = [sys.executable, "-m", "fgc_common.health", str(path), "--max-age", str(max_age)]
    return subprocess.run(cmd, capture_output=True).returncode


def test_heartbeat_file_is_fresh_while_connected_and_goes_stale_without_the_broker(broker, rig_config, stack, tmp_path):
    beat = tmp_path / "heartbeat" / "scheduler"
    s = stack(rig_config())
    s.env["FGC_HEARTBEAT_FILE"] = str(beat)
    s.start("scheduler")
    wait_until(lambda: beat.exists() and health(beat, 3) == 0, 60, "a fresh heartbeat file")
    broker.stop()  # the bus is gone: the service is not alive, whatever its loop does
    wait_until(lambda: health(beat, 3) == 1, 30, "the heartbeat file to go stale")
    assert s.alive("scheduler")  # not the service's call: a supervisor or health check acts on it
    assert sigterm_and_wait(s, "scheduler") == 0
