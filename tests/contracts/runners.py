"""Each service alone on a real broker, for the contract matrix: the Python services as their shells
with the real Bus (in this process), the camera-service and the operator CLI as real processes.
Each runner also knows how to make its service publish every type the registry lists it for."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
import tty
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from encoder_worker.config import EncoderWorkerSettings
from encoder_worker.service import EncoderWorker
from fgc_common import access
from fgc_common.config import BrokerSettings
from fgc_common.registry import EventType
from motor_gateway.config import MotorGatewaySettings
from motor_gateway.service import MotorGateway
from recorder.config import RecorderSettings
from recorder.service import Recorder
from scheduler.config import SchedulerSettings
from scheduler.service import SchedulerService
from tests.camera_service.conftest import BINARY, camera_entry
from tests.harness.broker import REPO, Broker
from tests.harness.bus_probe import Probe
from tests.harness.fakes import service_config
from tests.harness.procs import stop_process

from .matrix import EXAMPLES, RIG

T = EventType
SIM = tomllib.loads((REPO / "config" / "sim.toml").read_text())


@dataclass
class Running:
    """A service under contract: its name on the bus and whatever the runner keeps for the test."""

    service: str
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def source(self) -> str:
        return f"fgc/{RIG}/{self.service}"


def broker_settings(broker: Broker) -> BrokerSettings:
    """[broker] of a service under test: the test broker, the service logs in as its own user."""
    return BrokerSettings(**{**broker.client_config(), "keepalive_s": 5})


def example(event_type: str, name: str) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((EXAMPLES / event_type / f"{name}.json").read_text())
    return doc


@contextmanager
def scheduler(broker: Broker, **settings: Any) -> Iterator[Running]:
    values = {"restore_wait_s": 0.0, "settle_ms": 0, "interval_s": 0.5, "grid": {"yaw_deg": [0.0, 10.0]}, **settings}
    svc = SchedulerService(service_config("scheduler", SchedulerSettings(**values), broker=broker_settings(broker)))
    svc.start()
    try:
        yield Running("scheduler", {"shell": svc})
    finally:
        svc.stop()


@contextmanager
def motor_gateway(broker: Broker) -> Iterator[Running]:
    """On a pty the test holds as the firmware (extra["firmware"]: the master fd)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    table = {**SIM["motor_gateway"], "port": os.ttyname(slave), "reply_timeout_s": 0.5, "silence_timeout_s": 0.0}
    gw = MotorGateway(service_config("motor_gateway", MotorGatewaySettings(**table), broker=broker_settings(broker)))
    gw.start()
    try:
        yield Running("motor_gateway", {"shell": gw, "firmware": master})
    finally:
        gw.stop()
        os.close(master)
        os.close(slave)


@contextmanager
def encoder_worker(broker: Broker, tmp_path: Path) -> Iterator[Running]:
    s = EncoderWorkerSettings(
        spool_dir=str(tmp_path / "spool"), output_dir=str(tmp_path / "data"), instance="contract", thumbnail_px=0
    )
    broker.ensure_users({"encoder_worker_contract": access.ROLES["encoder_worker"]})  # its instance's user
    w = EncoderWorker(service_config("encoder_worker", s, broker=broker_settings(broker)))
    w.start()
    try:
        yield Running(w.service_name, {"shell": w, "spool": Path(w.spool_dir)})
    finally:
        w.stop()


@contextmanager
def recorder(broker: Broker, tmp_path: Path, **settings: Any) -> Iterator[Running]:
    s = RecorderSettings(
        db_path=str(tmp_path / "events.sqlite"),
        gap_grace_ms=0,
        batch_ms=0,
        output_dir=str(tmp_path / "data"),
        **settings,
    )
    r = Recorder(service_config("recorder", s, broker=broker_settings(broker)))
    r.start()
    try:
        yield Running("recorder", {"shell": r, "db": tmp_path / "events.sqlite"})
    finally:
        r.stop()


def rig_file(tmp_path: Path, broker: Broker, tables: dict[str, Any]) -> Path:
    from tests.harness.rigconfig import dump_toml

    path = tmp_path / "contract.toml"
    path.write_text(dump_toml({"rig": {"name": RIG}, "broker": broker.client_config(), **tables}))
    return path


@contextmanager
def camera_service(broker: Broker, tmp_path: Path, probe: Probe, cameras: list[str] | None = None) -> Iterator[Running]:
    """The built binary; its cameras at the given addresses (none given: one that is nowhere, so the
    service runs with every camera offline and no fake camera is needed)."""
    hosts = cameras or ["FGC-CONTRACT-NOWHERE"]
    entries = [camera_entry(f"cam{i}", h, "Mono8", 64, 48, frame_timeout_ms=1000) for i, h in enumerate(hosts)]
    cfg = rig_file(
        tmp_path,
        broker,
        {
            "camera_service": {
                "spool_dir": str(tmp_path / "spool"),
                "schema_dir": str(REPO / "schemas"),
                "cameras": entries,
            }
        },
    )
    with open(tmp_path / "camera_service.log", "ab") as log:  # the service has its own copy of the descriptor
        proc = subprocess.Popen([str(BINARY), "--config", str(cfg)], stdout=log, stderr=subprocess.STDOUT)
    try:
        probe.wait_type(
            T.SERVICE_STATUS,
            timeout=20,
            where=lambda m: m.topic == f"fgc/{RIG}/camera_service/status" and m.data["state"] == "online",
        )
        yield Running("camera_service", {"proc": proc})
    finally:
        stop_process(proc)


def operator_cli(broker: Broker, tmp_path: Path, *args: str) -> subprocess.Popen[str]:
    """`fgc control <args>` as a process (the operator role); read its output with communicate()."""
    cfg = rig_file(tmp_path, broker, {})
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "fgc_cli", "control", *args, "--config", str(cfg)],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def needs_binary() -> str | None:
    return None if BINARY.exists() else f"{BINARY} not built (make build)"


@contextmanager
def uplink(broker: Broker, tmp_path: Path, *, paused: bool = True, store: Any = None) -> Iterator[Running]:
    """The uplink's shell in this process on the real broker, with in-memory site links
    (tests/uplink/fakes.py): the contract is its bus side; tests/fleet runs it against a real site."""
    from fgc_common.bus import Bus
    from tests.harness.fakes import service_config
    from tests.uplink.fakes import RigStore, SitePg, SiteS3
    from uplink.config import UplinkSettings
    from uplink.service import Uplink

    rig = store or RigStore(tmp_path / "uplink-rig")
    settings = UplinkSettings(state_path=str(tmp_path / "uplink.sqlite"), start_paused=paused, poll_s=0.2,
                              status_s=0.5)  # fmt: skip
    cfg = service_config("uplink", settings, broker=broker_settings(broker))
    svc = Uplink(cfg, bus=Bus(cfg.broker, "rig1", "uplink"), pg=SitePg(), s3=SiteS3(),
                 store_path=str(rig.db), output_dir=str(rig.data))  # fmt: skip
    svc.start()
    try:
        yield Running("uplink", {"store": rig, "shell": svc})
    finally:
        svc.stop()
