"""The whole simulated rig under `make run`'s supervisor (deploy/scripts/run.sh), for the supervision
tests: a config with a free broker port, cameras on FGC_TEST_NET addresses, runtime files in tmp;
the supervisor's view of its programs over its XML-RPC socket; the process tree it started."""

from __future__ import annotations

import os
import signal
import subprocess
import tomllib
import xmlrpc.client
from pathlib import Path

from supervisor.xmlrpc import SupervisorTransport

from fgc_common import registry
from tests.harness.broker import REPO, free_port, wait_port
from tests.harness.bus_probe import Probe
from tests.harness.fake_cameras import camera_address, gvcp_discover
from tests.harness.rigconfig import SIM_CONFIG, deep_merge, dump_toml
from tests.harness.wait import wait_until as shared_wait_until

RUN_SH = REPO / "deploy" / "scripts" / "run.sh"
FIRST_CAMERA = 71  # 127.0.<FGC_TEST_NET>.71..74: apart from the other tests' cameras
# the roster (fgc_common.registry.SERVICES): the supervisor's groups, as supervisord.conf has them
SERVICES = registry.BUS_SERVICES
SIMULATORS = registry.SIMULATORS
# the optional ones (the uplink) start only for a config with their table: these rigs have none
PROGRAMS = tuple(s.name for s in registry.SERVICES if not s.optional)
OPTIONAL = tuple(s.name for s in registry.SERVICES if s.optional)


def wait_until(predicate, timeout: float, what: str, every: float = 0.2):
    """The suite's one wait (tests/harness/wait.py), polling every 0.2 s: each poll asks supervisord."""
    return shared_wait_until(predicate, timeout, what, interval=every)


def descendants(root: int) -> set[int]:
    """Every live process below root (by parent pid, from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rpartition(")")[2].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    out: set[int] = set()
    todo = [root]
    while todo:
        for child in children.get(todo.pop(), []):
            out.add(child)
            todo.append(child)
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except OSError:
        return False
    return state != "Z"


class SupervisedRig:
    def __init__(self, tmp_path: Path, **overrides):
        self.tmp = tmp_path
        self.run_dir = tmp_path / "run"
        self.data = tmp_path / "data"
        self.port = free_port()
        self.cameras = [camera_address(FIRST_CAMERA + i) for i in range(4)]
        self.config = self._write_config(overrides)
        self.terminal = tmp_path / "terminal.log"
        self.proc: subprocess.Popen | None = None
        self.seen: set[int] = set()  # every process of the rig ever seen, to check none is left

    def _write_config(self, overrides: dict) -> Path:
        with open(SIM_CONFIG, "rb") as f:
            cfg = tomllib.load(f)
        run = self.run_dir
        cams = [dict(c, device_id=addr) for c, addr in zip(cfg["camera_service"]["cameras"], self.cameras)]
        base = {
            "broker": {"host": "127.0.0.1", "port": self.port, "credentials_dir": str(run / "credentials")},
            # the broker's generated files in the run dir too; no TLS listener (its port is fixed)
            "mosquitto": {"dir": str(run / "mosquitto"), "tls_port": 0, "tls_dir": str(run / "tls")},
            "motor_sim": {"pty_link": str(run / "motor-sim.pty")},
            "motor_gateway": {"port": str(run / "motor-sim.pty")},
            "camera_service": {"spool_dir": str(run / "spool"), "schema_dir": str(REPO / "schemas"), "cameras": cams},
            "encoder_worker": {"spool_dir": str(run / "spool"), "output_dir": str(self.data), "instance": "0"},
            "recorder": {"db_path": str(run / "events.sqlite")},
            "dashboard": {"port": free_port(), "login_password_file": str(run / "dashboard_login.password")},
        }
        path = self.tmp / "rig.toml"
        path.write_text(dump_toml(deep_merge(deep_merge(cfg, base), overrides)))
        return path

    # ---- life ----------------------------------------------------------------------------------
    def start(self) -> SupervisedRig:
        for addr in self.cameras:
            if gvcp_discover(addr):
                raise RuntimeError(f"something already answers GVCP on {addr}")
        env = dict(os.environ)
        env.pop("FGC_CONFIG", None)
        env.update(
            FGC_CONFIG=str(self.config),
            FGC_RUN_DIR=str(self.run_dir),
            FGC_FAKE_CAMERA_FIRST=self.cameras[0],
        )
        # its own session: a signal the test sends goes to the supervisor alone, as Ctrl-C would; the child
        # holds its own copy of the log's descriptor
        with open(self.terminal, "ab") as out:
            self.proc = subprocess.Popen(
                [str(RUN_SH)], cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
        wait_until(lambda: (self.run_dir / "supervisor.sock").exists() or self.proc.poll() is not None, 30, "socket")
        assert self.proc.poll() is None, self.terminal.read_text()
        wait_port("127.0.0.1", self.port, timeout=30)
        return self

    def probe(self) -> Probe:
        """A read-only probe as the rig's own `viewer` user (a supervised rig has no test users)."""
        password = (self.run_dir / "credentials" / "viewer.password").read_text().strip()
        return Probe("127.0.0.1", self.port, client_id="viewer", username="viewer", password=password)

    def rpc(self) -> xmlrpc.client.ServerProxy:
        """A proxy of supervisord's XML-RPC interface, to use in a `with` block: its transport keeps its
        connection to the socket open between calls, and the block's end closes it."""
        secret = (self.run_dir / "supervisor.secret").read_text()
        transport = SupervisorTransport("fgc", secret, f"unix://{self.run_dir / 'supervisor.sock'}")
        return xmlrpc.client.ServerProxy("http://127.0.0.1", transport=transport)

    def infos(self) -> dict[str, dict]:
        with self.rpc() as proxy:
            infos = {i["name"]: i for i in proxy.supervisor.getAllProcessInfo()}
        self.note_tree()
        return infos

    def pids(self, names=PROGRAMS) -> dict[str, int]:
        infos = self.infos()
        return {n: infos[n]["pid"] for n in names}

    def wait_running(self, names, timeout: float = 90) -> dict[str, dict]:
        return wait_until(
            lambda: (lambda i: i if all(i[n]["statename"] == "RUNNING" for n in names) else None)(self.infos()),
            timeout,
            f"{', '.join(names)} RUNNING",
            every=0.5,
        )

    def note_tree(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.seen |= descendants(self.proc.pid)

    def signal(self, sig: int, timeout: float = 120) -> int:
        """Send sig to the supervisor alone and wait for it to exit; its exit code."""
        assert self.proc is not None
        self.note_tree()
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"supervisor still running {timeout}s after signal {sig}") from None

    def left_behind(self) -> list[int]:
        return sorted(p for p in self.seen if alive(p))

    def cleanup(self) -> None:
        """Whatever a failed test left running: the supervisor, then every process it ever had."""
        if self.proc is not None and self.proc.poll() is None:
            self.note_tree()
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for pid in self.left_behind():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    # ---- logs ----------------------------------------------------------------------------------
    def log(self, program: str) -> str:
        path = self.run_dir / "logs" / f"{program}.log"
        return path.read_text(errors="replace") if path.exists() else ""
