"""deploy/systemd: the rendered units verify, carry the restart policy and hardening the docs promise,
and each one's command works when started the way systemd starts it.

systemd is not PID 1 on the test machines, so no unit is started by systemd itself. Instead each unit's
ExecStart runs with only the unit's Environment (plus what systemd always sets: PATH, NOTIFY_SOCKET,
WATCHDOG_USEC), in its WorkingDirectory, with the specifiers it uses (%S, %t) pointed at a temporary
directory, as an unprivileged user where that user can run it (`fgc` if it exists, else `nobody`; the
venv's interpreter under /root is not reachable for others here, so Python units run as the test's
user). The test is the notify socket: READY=1, WATCHDOG=1 and STOPPING=1 must arrive, and SIGTERM
(systemd's KillSignal) must end the process with exit 0 within TimeoutStopSec.
"""

from __future__ import annotations

import os
import pwd
import shlex
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import tomllib
from pathlib import Path

import pytest

from tests.harness.broker import REPO, free_port, wait_port
from tests.harness.fake_cameras import camera_address
from tests.harness.rigconfig import SIM_CONFIG, deep_merge, dump_toml

pytestmark = [pytest.mark.integration]

INSTALL = REPO / "deploy" / "systemd" / "install.sh"
SYSTEMD_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
RIG_UNITS = ("broker", "motor_gateway", "scheduler", "camera_service", "encoder_worker", "recorder", "dashboard")
SIM_UNITS = ("motor_sim", "cameras")
PYTHON_UNITS = ("motor_sim", "motor_gateway", "scheduler", "encoder_worker", "recorder", "dashboard")


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> every value given (systemd allows repeated keys)."""
    out: dict[str, dict[str, list[str]]] = {}
    section = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            out.setdefault(section, {})
            continue
        key, _, value = line.partition("=")
        out[section].setdefault(key.strip(), []).append(value.strip())
    return out


def one(unit: dict, section: str, key: str) -> str:
    values = unit[section].get(key, [])
    assert len(values) == 1, f"[{section}] {key}: {values}"
    return values[0]


@pytest.fixture(scope="module")
def deployed():
    """Units rendered with this checkout as PREFIX and a test rig file as CONFIG, in a directory the
    unit's user can reach (pytest's own tmp dirs are private to the test's user)."""
    root = Path(tempfile.mkdtemp(prefix="fgc-units-"))
    root.chmod(0o755)
    state, runtime = root / "state", root / "runtime"
    user = unit_user()
    # the spool too: every unit runs as the one user on a rig, but here the Python units run as root (the
    # venv lives under /root) and the camera-service, which checks the spool's owner, as the unit's user
    for d in (state / "fgc", runtime / "fgc", runtime / "fgc" / "spool", root / "data"):
        d.mkdir(parents=True)
        if os.geteuid() == 0:  # as systemd does for StateDirectory= and RuntimeDirectory=
            os.chown(d, user[1], user[2])
    for d in (state, runtime):
        d.chmod(0o755)
    with open(SIM_CONFIG, "rb") as f:
        cfg = tomllib.load(f)
    run = runtime / "fgc"
    cfg = deep_merge(
        cfg,
        {
            "broker": {"port": free_port()},
            "mosquitto": {"tls_port": 0},  # the TLS listener's port is fixed; these tests need none
            "motor_sim": {"pty_link": str(run / "motor-sim.pty")},
            "motor_gateway": {"port": str(run / "motor-sim.pty")},
            # nothing answers at these addresses: the camera-service keeps retrying, which is all this needs
            "camera_service": {
                "spool_dir": str(run / "spool"),
                "schema_dir": "schemas",
                "cameras": [
                    dict(c, device_id=camera_address(81 + i)) for i, c in enumerate(cfg["camera_service"]["cameras"])
                ],
            },
            "encoder_worker": {"spool_dir": str(run / "spool"), "output_dir": str(root / "data"), "instance": "0"},
            "recorder": {"db_path": str(state / "fgc" / "events.sqlite")},
            "dashboard": {"port": free_port(), "login_password_file": str(state / "fgc" / "dashboard_login.password")},
        },
    )
    config = root / "rig.toml"
    config.write_text(dump_toml(cfg))
    units = root / "units"
    env = dict(os.environ, PREFIX=str(REPO), CONFIG=str(config), FGC_USER="fgc", DATA_ROOT=str(root / "data"))
    subprocess.run([str(INSTALL), "render", str(units)], env=env, check=True)
    yield {"root": root, "units": units, "config": config, "state": state, "runtime": runtime, "cfg": cfg}
    shutil.rmtree(root, ignore_errors=True)


def test_rendered_units_verify(deployed):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze missing (apt-get install systemd)")
    files = sorted(str(p) for p in deployed["units"].glob("fgc*.service")) + sorted(
        str(p) for p in deployed["units"].glob("fgc*.target")
    )
    assert len(files) == len(RIG_UNITS) + len(SIM_UNITS) + 2
    res = subprocess.run(["systemd-analyze", "verify", "--man=no", *files], capture_output=True, text=True)
    assert res.returncode == 0 and not res.stdout.strip() and not res.stderr.strip(), res.stdout + res.stderr


def test_restart_policy_hardening_and_grouping(deployed):
    units = deployed["units"]
    for name in RIG_UNITS + SIM_UNITS:
        u = parse_unit(units / f"fgc-{name}.service")
        s = u["Service"]
        assert one(u, "Service", "Restart") == "always" and int(one(u, "Service", "RestartSec")) > 0, name
        assert int(one(u, "Unit", "StartLimitBurst")) > 1 and int(one(u, "Unit", "StartLimitIntervalSec")) > 0
        assert one(u, "Service", "User") == "fgc" and one(u, "Service", "WorkingDirectory") == str(REPO)
        assert f"FGC_CONFIG={deployed['config']}" in s["Environment"], name
        for key, value in (("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("PrivateTmp", "yes")):
            assert one(u, "Service", key) == value, (name, key)
        assert one(u, "Service", "ProtectHome") == "yes" and one(u, "Service", "StateDirectory") == "fgc"
        if one(u, "Service", "Type") == "notify" and name != "broker":
            assert int(one(u, "Service", "WatchdogSec")) >= 15, name  # beats come every <= 5 s
        if name in RIG_UNITS and name != "broker":
            assert "fgc-broker.service" in " ".join(u["Unit"]["After"]) and u["Unit"]["Wants"] == ["fgc-broker.service"]
            assert one(u, "Unit", "PartOf") == "fgc.target"
        if name in SIM_UNITS:
            assert one(u, "Unit", "PartOf") == "fgc-sim.target" and "SIMULATION ONLY" in one(u, "Unit", "Description")
    gateway = parse_unit(units / "fgc-motor_gateway.service")
    assert one(gateway, "Service", "SupplementaryGroups") == "dialout"
    assert "fgc-motor_sim.service" in one(gateway, "Unit", "After")
    rig = " ".join(parse_unit(units / "fgc.target")["Unit"]["Wants"]).split()
    assert sorted(r for r in rig if r.startswith("fgc-")) == sorted(f"fgc-{n}.service" for n in RIG_UNITS)
    sim = one(parse_unit(units / "fgc-sim.target"), "Unit", "Wants").split()
    assert sorted(sim) == sorted(["fgc.target", *(f"fgc-{n}.service" for n in SIM_UNITS)])
    assert "dialout" in (units / "fgc.sysusers").read_text()


# ---- starting a unit's command the way systemd would ---------------------------------------------


def unit_user() -> tuple[str, int, int]:
    for name in ("fgc", "nobody"):
        try:
            pw = pwd.getpwnam(name)
        except KeyError:
            continue
        return name, pw.pw_uid, pw.pw_gid
    raise RuntimeError("no unprivileged user")


def runs_as(user: tuple[str, int, int], argv0: str, needs_python: bool, workdir: str) -> bool:
    """Whether the unit's user can run the command at all (a venv whose interpreter lives under /root
    cannot be, for anyone else)."""
    if os.geteuid() != 0:
        return False
    _, uid, gid = user
    drop = ["setpriv", f"--reuid={uid}", f"--regid={gid}", "--clear-groups"]
    checks = [[*drop, "test", "-x", argv0]]
    if needs_python:  # the way broker.sh and the units call it
        checks.append([*drop, "sh", "-c", "test -x .venv/bin/python && .venv/bin/python -c 'import fgc_common'"])
    return all(subprocess.run(c, capture_output=True, cwd=workdir).returncode == 0 for c in checks)


class UnitProcess:
    """One unit's ExecStart, started as systemd would, with a notify socket the test reads."""

    def __init__(self, deployed: dict, name: str):
        self.name = name
        self.unit = parse_unit(deployed["units"] / f"fgc-{name}.service")
        self.root: Path = deployed["root"]
        expand = {"%S": str(deployed["state"]), "%t": str(deployed["runtime"]), "%%": "%"}
        exec_start = one(self.unit, "Service", "ExecStart")
        for spec, value in expand.items():
            exec_start = exec_start.replace(spec, value)
        self.argv = shlex.split(exec_start)
        self.env = {"PATH": SYSTEMD_PATH, "LANG": "C.UTF-8"}
        for assignment in self.unit["Service"].get("Environment", []):
            for pair in shlex.split(assignment):
                key, _, value = pair.partition("=")
                for spec, v in expand.items():
                    value = value.replace(spec, v)
                self.env[key] = value
        self.sock_path = self.root / f"notify-{name}.sock"
        self.sock_path.unlink(missing_ok=True)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(self.sock_path))
        self.env["NOTIFY_SOCKET"] = str(self.sock_path)
        watchdog = self.unit["Service"].get("WatchdogSec")
        if watchdog:
            self.env["WATCHDOG_USEC"] = str(int(watchdog[0]) * 1_000_000)
        self.user = unit_user()
        self.as_user = runs_as(
            self.user, self.argv[0], name != "camera_service", one(self.unit, "Service", "WorkingDirectory")
        )
        if name == "camera_service" and os.geteuid() == 0:
            # it refuses a spool it does not own, so the spool is whoever runs it: the unit's user, or root
            # where that user cannot reach this checkout (a clone inside a 0700 directory such as mktemp's)
            uid, gid = self.user[1:] if self.as_user else (0, 0)
            os.chown(deployed["runtime"] / "fgc" / "spool", uid, gid)
        self.log = open(self.root / f"{name}.log", "wb")
        self.proc: subprocess.Popen | None = None
        self.messages: list[str] = []

    def start(self) -> UnitProcess:
        argv = self.argv
        if self.as_user:
            _, uid, gid = self.user
            argv = ["setpriv", f"--reuid={uid}", f"--regid={gid}", "--clear-groups", *argv]
            os.chmod(self.sock_path, 0o777)  # systemd's socket is writable by every service user too
        self.proc = subprocess.Popen(
            argv,
            cwd=one(self.unit, "Service", "WorkingDirectory"),
            env=self.env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        return self

    def wait_message(self, message: str, timeout: float, count: int = 1) -> None:
        """Read the notify socket until `message` has arrived `count` times in all."""
        deadline = time.monotonic() + timeout
        while self.messages.count(message) < count:
            exited = self.proc is not None and self.proc.poll() is not None
            left = deadline - time.monotonic()
            self.sock.settimeout(0.05 if exited else max(0.01, min(left, 0.5)))
            try:
                self.messages += self.sock.recv(4096).decode().split("\n")
                continue
            except TimeoutError:
                pass
            if left <= 0 or exited:  # nothing more can come
                raise AssertionError(
                    f"fgc-{self.name}: {message} not {count}x in {timeout}s "
                    f"(got {self.messages}, exit {self.proc.poll()}):\n"
                    + (self.root / f"{self.name}.log").read_text(errors="replace")[-3000:]
                )

    def stop(self) -> int:
        """systemd's stop: KillSignal (SIGTERM) to the main process, TimeoutStopSec to exit."""
        assert self.proc is not None
        grace = float(one(self.unit, "Service", "TimeoutStopSec"))
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(grace)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            raise AssertionError(f"fgc-{self.name} did not stop within TimeoutStopSec={grace:g}") from None

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self.sock.close()
        self.log.close()


@pytest.fixture(scope="module")
def unit_broker(deployed):
    """The broker, from fgc-broker.service's own command (mosquitto says READY=1 itself)."""
    b = UnitProcess(deployed, "broker").start()
    try:
        b.wait_message("READY=1", 30)
        wait_port("127.0.0.1", deployed["cfg"]["broker"]["port"], timeout=10)
        assert (deployed["state"] / "fgc" / "mosquitto" / "mosquitto.conf").exists()  # %S/fgc, as StateDirectory
        # on a rig the broker and every service are the one user; here the broker ran as root, so hand the
        # passwords it made to the unit user the camera-service runs as (root reads them anyway)
        if os.geteuid() == 0:
            _, uid, gid = unit_user()
            for p in [
                deployed["state"] / "fgc" / "credentials",
                *(deployed["state"] / "fgc" / "credentials").iterdir(),
            ]:
                os.chown(p, uid, gid)
        yield b
        assert b.stop() == 0
    finally:
        b.close()


def camera_service_notifies() -> bool:
    src = REPO / "services" / "camera_service" / "src"
    return any("NOTIFY_SOCKET" in p.read_text(errors="replace") for p in src.glob("*.cpp"))


@pytest.mark.parametrize(
    "name",
    [
        *PYTHON_UNITS,
        pytest.param(
            "camera_service",
            marks=pytest.mark.xfail(
                not camera_service_notifies(),
                reason="the camera-service's own sd_notify (READY/WATCHDOG from its loop) is not in this tree yet",
                run=False,  # it would only wait the READY timeout out; runs as soon as the source notifies
                strict=True,
            ),
        ),
    ],
)
def test_unit_command_notifies_ready_watchdog_stopping_and_stops_with_0(deployed, unit_broker, name):
    if name == "camera_service" and not (REPO / "build" / "camera_service" / "fgc-camera-service").exists():
        pytest.skip("fgc-camera-service not built (make build)")
    p = UnitProcess(deployed, name)
    try:
        p.start()
        p.wait_message("READY=1", 60)
        p.wait_message("WATCHDOG=1", 30, count=p.messages.count("WATCHDOG=1") + 2)  # it keeps beating
        assert p.stop() == 0, (deployed["root"] / f"{name}.log").read_text()[-3000:]
        p.wait_message("STOPPING=1", 5)
        assert p.messages.index("READY=1") < p.messages.index("STOPPING=1")
        assert p.messages.count("READY=1") == 1
    finally:
        p.close()
