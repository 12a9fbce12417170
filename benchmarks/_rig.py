"""Shared by the benchmarks: a rig config from config/sim.toml, the test fixtures' broker, services and
fake cameras as real processes, a lean recording MQTT client, and CPU/RSS of a process from /proc.

Every bench broker runs the rig's access control (tests/harness/broker.py: no anonymous clients), so
the logins are made here and nowhere else: `broker_config` points a config at a broker (each service
then logs in as its own user), `bus_settings` does the same for a service's client run in-process, and
`raw_client` / `cli_login` log a bench client or mosquitto_pub/mosquitto_sub in as the broker's
test-only user for its client id. `site_running` is the fleet suites' site."""

from __future__ import annotations

import json
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

REPO = Path(__file__).resolve().parents[1]
for p in (REPO, REPO / "services", REPO / "benchmarks"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import paho.mqtt.client as mqtt  # noqa: E402

from fgc_common.config import BrokerSettings  # noqa: E402
from fgc_common.envelope import make_envelope  # noqa: E402
from tests.harness.broker import Broker  # noqa: E402  (re-exported for the suites)
from tests.harness.fake_cameras import skip_reason, start_fake_cameras  # noqa: E402,F401
from tests.harness.rigconfig import SIM_CONFIG, deep_merge, dump_toml  # noqa: E402
from tests.harness.stack import COMMANDS, Stack  # noqa: E402

if TYPE_CHECKING:
    from fgc_site.site import Site

RIG = "rig1"
CAMERA_BINARY = Path(COMMANDS["camera_service"][0])
INSTANCE = "bench"  # the encoder-worker instance of every bench config (its broker user: encoder_worker_bench)


def workdir(prefix: str, shm: bool = False) -> Path:
    """A fresh directory for one suite's run (on tmpfs when shm, like the rig's spool)."""
    base = "/dev/shm" if shm and Path("/dev/shm").is_dir() else None
    return Path(tempfile.mkdtemp(prefix=f"fgc-bench-{prefix}-", dir=base))


def remove(work: Path) -> None:
    """Delete a suite's directory after a run (FGC_BENCH_KEEP=1 keeps it, with the services' logs)."""
    if not os.environ.get("FGC_BENCH_KEEP"):
        shutil.rmtree(work, ignore_errors=True)


@contextmanager
def site_running() -> Iterator[Site]:
    """A whole site (PostgreSQL, SeaweedFS, the central broker: tests/fleet's) for one suite; stopped after it,
    and its directory deleted (FGC_KEEP_SITE=1 keeps it, with the servers' logs)."""
    from tests.fleet.conftest import start_site  # only the fleet's suites need a site

    site = start_site()
    try:
        yield site
    finally:
        site.stop()
        if not os.environ.get("FGC_KEEP_SITE"):
            shutil.rmtree(site.settings.root, ignore_errors=True)


def rig_config(work: Path, broker: Broker, **tables: Any) -> Path:
    """config/sim.toml pointed at the bench broker with every run path under `work`, tables merged over it."""
    with open(SIM_CONFIG, "rb") as f:
        cfg = tomllib.load(f)
    run = work / "run"
    run.mkdir(parents=True, exist_ok=True)
    base = {
        "logging": {"level": "WARNING"},
        "motor_sim": {"pty_link": str(run / "motor-sim.pty")},
        "motor_gateway": {"port": str(run / "motor-sim.pty")},
        "camera_service": {"spool_dir": str(run / "spool"), "schema_dir": str(REPO / "schemas")},
        "encoder_worker": {"spool_dir": str(run / "spool"), "output_dir": str(work / "data"), "instance": INSTANCE},
        "recorder": {"db_path": str(run / "events.sqlite")},
    }
    cfg = broker_config(broker, deep_merge(deep_merge(cfg, base), tables))
    path = work / "rig.toml"
    path.write_text(dump_toml(cfg))
    return path


# ---- logins (the broker refuses anonymous clients) ---------------------------------------------------
def broker_config(broker: Broker, cfg: dict[str, Any]) -> dict[str, Any]:
    """`cfg` pointed at this broker: its [broker] table (host, port, the test credentials_dir), so each
    service logs in as its own user, and the users the config implies (a configured encoder-worker
    instance: encoder_worker_<instance>) made on the broker."""
    cfg = deep_merge(cfg, {"broker": broker.client_config()})
    broker.ensure_config_users(cfg)
    return cfg


def encoder_user(broker: Broker, instance: str = INSTANCE) -> str:
    """The broker user of an encoder-worker instance that no config names (a second worker started with
    FGC_ENCODER_WORKER__INSTANCE, the worker's path run in-process), made on the broker with its role."""
    broker.ensure_config_users({"encoder_worker": {"instance": instance}})
    return f"encoder_worker_{instance}"


def bus_settings(broker: Broker) -> BrokerSettings:
    """[broker] settings for a service's client run in-process (fgc_common.bus, recorder.replay): it logs
    in as the service it names, with that user's password from the test credentials."""
    return broker.client_settings()


def login(broker: Broker, client_id: str) -> tuple[str, str]:
    """(user, password) of a raw bench client: the broker's test-only user for its client id, made on
    demand (the broker makes the user name the client id: use_username_as_clientid)."""
    return broker.login(client_id)


def raw_client(broker: Broker, client_id: str, **options: Any) -> mqtt.Client:
    """A paho client (MQTT v5) with its login set (`login`); not connected yet."""
    client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id, protocol=mqtt.MQTTv5, **options)
    client.username_pw_set(*login(broker, client_id))
    return client


def cli_login(broker: Broker, client_id: str) -> list[str]:
    """mosquitto_pub/mosquitto_sub arguments: the broker's address, the client id and its login (-u/-P)."""
    user, password = login(broker, client_id)
    return ["-h", broker.host, "-p", str(broker.port), "-i", client_id, "-u", user, "-P", password]


def camera_tables(hosts: list[str], formats: list[str], width: int, height: int, **extra: Any) -> list[dict]:
    return [
        {
            "label": f"cam{i}",
            "device_id": host,
            "pixel_format": fmt,
            "width": width,
            "height": height,
            "offset_x": 0,
            "offset_y": 0,
            "exposure_us": 2000.0,
            "gain_db": 0.0,
            "packet_size": 8192,
            "inter_packet_delay": 0,
            "frame_timeout_ms": 3000,
            **extra,
        }
        for i, (host, fmt) in enumerate(zip(hosts, formats))
    ]


# ---- the bus ----------------------------------------------------------------------------------------
@dataclass
class Msg:
    topic: str
    env: dict[str, Any]
    at: float  # time.monotonic() on arrival
    wall_ms: float  # time.time() * 1000 on arrival

    @property
    def type(self) -> str | None:
        return self.env.get("type")

    @property
    def data(self) -> dict[str, Any]:
        return self.env.get("data", {})


class BenchClient:
    """Records every message under the given filters with its arrival time (monotonic and wall clock).

    Unlike the tests' probe it keeps parsed messages per type and sets TCP_NODELAY, so it can take
    thousands of events per second and send without Nagle's delay."""

    def __init__(self, broker: Broker, filters: tuple[str, ...] = (f"fgc/{RIG}/#",), client_id: str = "bench"):
        self.by_type: dict[str, list[Msg]] = {}
        self.count = 0
        self.cond = threading.Condition()
        self.hooks: list[Callable[[Msg], None]] = []
        self._seq = 0
        self.client = raw_client(broker, client_id)
        self.client.max_inflight_messages_set(1000)
        subscribed = threading.Event()
        refused: list[str] = []

        def on_connect(c, u, f, rc, p):
            if rc.is_failure:  # refused (e.g. not authorised): say so instead of waiting for a SUBACK
                refused.append(str(rc))
                subscribed.set()
                return
            sock = c.socket()
            if sock is not None:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            c.subscribe([(flt, 1) for flt in filters])

        self.client.on_connect = on_connect
        self.client.on_subscribe = lambda *a: subscribed.set()
        self.client.on_message = self._on_message
        self.client.connect(broker.host, broker.port)
        self.client.loop_start()
        if not subscribed.wait(10) or refused:
            self.close()
            raise ConnectionError(f"bench client {client_id} could not subscribe; CONNACK: {refused or 'none'}")

    def _on_message(self, client, userdata, msg) -> None:
        at, wall = time.monotonic(), time.time() * 1000.0
        try:
            env = json.loads(msg.payload)
        except ValueError:
            return
        if not isinstance(env, dict):
            return
        m = Msg(msg.topic, env, at, wall)
        for hook in self.hooks:
            hook(m)
        with self.cond:
            self.by_type.setdefault(env.get("type", ""), []).append(m)
            self.count += 1
            self.cond.notify_all()

    def of(self, event_type: str) -> list[Msg]:
        with self.cond:
            return list(self.by_type.get(event_type, []))

    def wait(self, predicate: Callable[[], Any], timeout: float, what: str = "condition") -> Any:
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out after {timeout:.0f}s waiting for {what}")
                self.cond.wait(min(left, 0.5))

    def send(self, topic: str, event_type: str, data: dict, qos: int = 1) -> mqtt.MQTTMessageInfo:
        self._seq += 1
        env = make_envelope(f"fgc/{RIG}/bench", event_type, data, self._seq)
        return self.client.publish(topic, json.dumps(env), qos=qos)

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def wait_online(bus: BenchClient, services: list[str], timeout: float = 30.0) -> None:
    """Until every named service published its retained online status."""

    def online() -> bool:
        up = {
            m.data.get("service")
            for m in bus.by_type.get("fgc.service.status.v1", [])
            if m.data.get("state") == "online"
        }
        return all(any(u and u.startswith(s) for u in up) for s in services)

    bus.wait(online, timeout, f"{services} online")


# ---- processes -----------------------------------------------------------------------------------------
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU of a process so far (its threads included)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def memory_mib(pid: int) -> dict[str, float]:
    """Resident memory now (rss: anon + file + shmem parts) and at its peak (VmHWM), in MiB."""
    keys = {"VmRSS": "rss", "VmHWM": "peak", "RssAnon": "anon", "RssFile": "file", "RssShmem": "shmem"}
    out = dict.fromkeys(keys.values(), float("nan"))
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in keys:
            out[keys[key]] = round(int(value.split()[0]) / 1024, 1)
    return out


class CpuMeter:
    """CPU per process over a window, as a percentage of one core."""

    def __init__(self, pids: dict[str, int]):
        self.pids = pids
        self._t0 = time.monotonic()
        self._c0 = {n: cpu_seconds(p) for n, p in pids.items()}

    def percent(self) -> dict[str, float]:
        dt = time.monotonic() - self._t0
        return {n: round(100.0 * (cpu_seconds(p) - self._c0[n]) / dt, 1) for n, p in self.pids.items()}


def service_pids(stack: Stack, broker: Broker | None = None) -> dict[str, int]:
    pids = {name: proc.pid for name, proc in stack.procs.items() if proc.poll() is None}
    if broker is not None and broker.proc is not None:
        pids["mosquitto"] = broker.proc.pid
    return pids
