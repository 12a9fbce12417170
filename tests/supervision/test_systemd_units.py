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

from fgc_common import confinement, registry
from fgc_common.provision import MosquittoSettings, certs
from fgc_contracts import deploy_units
from tests.harness.broker import REPO, free_port, wait_port
from tests.harness.fake_cameras import camera_address
from tests.harness.rigconfig import SIM_CONFIG, deep_merge, dump_toml

pytestmark = [pytest.mark.integration]

INSTALL = REPO / "deploy" / "systemd" / "install.sh"
SYSTEMD_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
RIG_UNITS = tuple(s.name for s in registry.SERVICES if not s.simulator)
SIM_UNITS = registry.SIMULATORS
PYTHON_UNITS = tuple(s.name for s in registry.SERVICES if s.language == "python")
DROPIN = "fgc-.service.d/10-hardening.conf"


def unit_file(units: Path, name: str) -> Path:
    return units / deploy_units.unit_name(registry.service(name))


def parse_unit(path: Path, dropin: Path | None = None) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> every value given (systemd allows repeated keys); a unit fgc-*.service is read
    with the shared drop-in applied after it, as systemd does."""
    out: dict[str, dict[str, list[str]]] = {}
    if dropin is None and path.name.startswith("fgc-") and path.name.endswith(".service"):
        dropin = path.parent / DROPIN
    for source in (path, dropin) if dropin and dropin.exists() and dropin != path else (path,):
        section = ""
        for raw in source.read_text().splitlines():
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
    # as systemd (StateDirectory=, RuntimeDirectory=) and fgc.tmpfiles make them; here one user for all:
    # the Python units may run as root (a venv under /root), the camera-service checks the spool's owner
    dirs = [state / "fgc" / n for n in ("broker", "recorder", "dashboard", "credentials")]
    for d in (*dirs, runtime / "fgc" / "motor", runtime / "fgc" / "spool", root / "data"):
        d.mkdir(parents=True)
        if os.geteuid() == 0:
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
            "motor_sim": {"pty_link": str(run / "motor" / "motor-sim.pty")},
            "motor_gateway": {"port": str(run / "motor" / "motor-sim.pty")},
            # nothing answers at these addresses: the camera-service keeps retrying, which is all this needs
            "camera_service": {
                "spool_dir": str(run / "spool"),
                "schema_dir": "schemas",
                "cameras": [
                    dict(c, device_id=camera_address(81 + i)) for i, c in enumerate(cfg["camera_service"]["cameras"])
                ],
            },
            "encoder_worker": {"spool_dir": str(run / "spool"), "output_dir": str(root / "data")},
            "recorder": {"db_path": str(state / "fgc" / "recorder" / "events.sqlite")},
            "dashboard": {"port": free_port()},  # its login file: where its unit says (its StateDirectory)
            # optional: a rig with a site; nothing answers there, the uplink keeps retrying (its link is down)
            "uplink": {
                "postgres": {"host": "127.0.0.1", "port": free_port()},
                "s3": {"endpoint": f"https://127.0.0.1:{free_port()}"},
            },
        },
    )
    config = root / "rig.toml"
    config.write_text(dump_toml(cfg))
    # what install.sh makes before the first start: the certificates the dashboard unit loads
    certs(MosquittoSettings(tls_dir=str(state / "fgc" / "tls")))
    units = root / "units"
    env = dict(os.environ, PREFIX=str(REPO), CONFIG=str(config), DATA_ROOT=str(root / "data"))
    subprocess.run([str(INSTALL), "render", str(units)], env=env, check=True)
    yield {"root": root, "units": units, "config": config, "state": state, "runtime": runtime, "cfg": cfg}
    shutil.rmtree(root, ignore_errors=True)


def test_rendered_units_verify(deployed):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze missing (apt-get install systemd)")
    units = deployed["units"]
    names = [deploy_units.enabled_name(s) for s in registry.SERVICES] + ["fgc.target", "fgc-sim.target"]
    assert len(list(units.glob("fgc*.service"))) == len(RIG_UNITS) + len(SIM_UNITS)
    # from the rendered directory as the unit path, so the shared drop-in and the template apply
    env = dict(os.environ, SYSTEMD_UNIT_PATH=f"{units}:")
    res = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", *names], capture_output=True, text=True, cwd=units, env=env
    )
    assert res.returncode == 0 and not res.stdout.strip() and not res.stderr.strip(), res.stdout + res.stderr


def test_the_units_are_the_roster_and_share_one_hardening_drop_in(deployed):
    """Nine programs, one generated unit each; what they share is written once, in the drop-in."""
    units = deployed["units"]
    assert sorted(p.name for p in units.glob("fgc*.service")) == sorted(
        deploy_units.unit_name(s) for s in registry.SERVICES
    )
    shared = parse_unit(units / DROPIN, dropin=units / DROPIN)["Service"]
    for key in (
        "SystemCallArchitectures",
        "ProtectProc",
        "ProcSubset",
        "IPAddressDeny",
        "DevicePolicy",
        "ProtectSystem",
    ):
        assert key in shared, key
    assert shared["IPAddressDeny"] == ["any"]
    # what differs between units is in each unit (a drop-in would override the unit's value)
    mdwe = {
        s.name: parse_unit(unit_file(units, s.name))["Service"]["MemoryDenyWriteExecute"] for s in registry.SERVICES
    }
    assert all(v == ["yes"] for v in mdwe.values()), mdwe
    for s in registry.SERVICES:  # an allow list first, then nothing privileged, then what it needs back
        filters = parse_unit(unit_file(units, s.name))["Service"]["SystemCallFilter"]
        assert filters[:2] == ["@system-service", "~@privileged"], (s.name, filters)
    for s in registry.SERVICES:
        text = unit_file(units, s.name).read_text()
        own = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
        assert len(own) <= 40, (s.name, len(own))  # the shared part is not repeated
        for key in ("NoNewPrivileges", "SystemCallArchitectures", "ProtectSystem", "Restart="):
            assert key not in text, (s.name, key)
        # a drop-in is read after the unit and wins: a unit must not set what the drop-in sets
        unit = parse_unit(unit_file(units, s.name), dropin=units / "none")
        for section, keys in parse_unit(units / DROPIN, dropin=units / DROPIN).items():
            clash = set(keys) & set(unit.get(section, {}))
            assert not clash, (s.name, section, clash)


def test_restart_policy_hardening_and_grouping(deployed):
    units = deployed["units"]
    users = set()
    for name in RIG_UNITS + SIM_UNITS:
        u = parse_unit(unit_file(units, name))
        s = u["Service"]
        assert one(u, "Service", "Restart") == "always" and int(s["RestartSec"][0]) > 0, name
        assert int(one(u, "Unit", "StartLimitBurst")) > 1 and int(one(u, "Unit", "StartLimitIntervalSec")) > 0
        assert one(u, "Service", "User") == confinement.program_users()[name], name
        assert one(u, "Service", "WorkingDirectory") == str(REPO)
        users.add(one(u, "Service", "User"))
        assert f"FGC_CONFIG={deployed['config']}" in s["Environment"], name
        for key, value in (("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("PrivateTmp", "yes")):
            assert one(u, "Service", key) == value, (name, key)
        assert one(u, "Service", "ProtectHome") == "yes"
        assert "MemoryMax" in s and "TasksMax" in s and s["IPAddressAllow"][0].startswith("localhost"), name
        # no unit shares a state directory: systemd would chown it to each unit's user in turn
        assert all(d.startswith(f"fgc/{name}") for d in s.get("StateDirectory", [])), name
        creds = [c.partition(":")[0] for c in s.get("LoadCredential", [])]
        svc = registry.service(name)
        if svc.bus_user:
            assert "FGC_BROKER__CREDENTIALS_DIR=%d" in s["Environment"], name
            own = [f"{name}_%i" if svc.scaled else name, *(x for x, _ in svc.extra_users)]
            assert [c.removesuffix(".password") for c in creds if c.endswith(".password")] == own, name
        else:
            assert not creds, name
        if one(u, "Service", "Type") == "notify" and name != "broker":
            assert int(one(u, "Service", "WatchdogSec")) >= 15, name  # beats come every <= 5 s
        if name in RIG_UNITS and name != "broker":
            assert "fgc-broker.service" in " ".join(u["Unit"]["After"]) and u["Unit"]["Wants"] == ["fgc-broker.service"]
            assert one(u, "Unit", "PartOf") == "fgc.target"
        if name in SIM_UNITS:
            assert one(u, "Unit", "PartOf") == "fgc-sim.target" and "SIMULATION ONLY" in one(u, "Unit", "Description")
    assert len(users) == len(RIG_UNITS) + len(SIM_UNITS) - 1  # the simulator runs as the gateway's user
    gateway = parse_unit(units / "fgc-motor_gateway.service")
    assert "dialout" in one(gateway, "Service", "SupplementaryGroups").split()
    assert one(gateway, "Service", "PrivateDevices") == "no" and "char-ttyUSB rw" in gateway["Service"]["DeviceAllow"]
    assert "fgc-motor_sim.service" in one(gateway, "Unit", "After")
    recorder = parse_unit(units / "fgc-recorder.service")
    assert str(deployed["root"] / "data") in one(recorder, "Service", "ReadWritePaths").split()  # retention deletes
    dashboard = parse_unit(units / "fgc-dashboard.service")
    login = [e for e in dashboard["Service"]["Environment"] if e.startswith("FGC_DASHBOARD__LOGIN_PASSWORD_FILE=")]
    assert login == ["FGC_DASHBOARD__LOGIN_PASSWORD_FILE=%S/fgc/dashboard/login.password"]
    assert one(dashboard, "Service", "StateDirectory") == "fgc/dashboard"  # where it can write that file
    rig = " ".join(parse_unit(units / "fgc.target")["Unit"]["Wants"]).split()
    assert sorted(r for r in rig if r.startswith("fgc-")) == sorted(
        deploy_units.enabled_name(registry.service(n)) for n in RIG_UNITS if not registry.service(n).optional
    )  # an optional service (the uplink) is enabled by hand on a rig whose config has its table
    sim = one(parse_unit(units / "fgc-sim.target"), "Unit", "Wants").split()
    assert sorted(sim) == sorted(["fgc.target", *(f"fgc-{n}.service" for n in SIM_UNITS)])
    sysusers = (units / "fgc.sysusers").read_text()
    assert "m fgc-motor_gateway dialout" in sysusers
    for user in set(confinement.program_users().values()):
        assert f"u {user} " in sysusers, user


# ---- starting a unit's command the way systemd would ---------------------------------------------


def unit_user() -> tuple[str, int, int]:
    for name in ("nobody",):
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
        self.unit = parse_unit(unit_file(deployed["units"], name))
        self.root: Path = deployed["root"]
        creds = self.root / "credentials" / name  # what systemd makes of LoadCredential= (%d)
        self.expand = {
            "%S": str(deployed["state"]),
            "%t": str(deployed["runtime"]),
            "%i": "0",
            "%d": str(creds),
            "%%": "%",
        }
        self.argv = shlex.split(self._expand(one(self.unit, "Service", "ExecStart")))
        self.pre = [shlex.split(self._expand(c)) for c in self.unit["Service"].get("ExecStartPre", [])]
        self.env = {"PATH": SYSTEMD_PATH, "LANG": "C.UTF-8"}
        for assignment in self.unit["Service"].get("Environment", []):
            for pair in shlex.split(assignment):
                key, _, value = pair.partition("=")
                self.env[key] = self._expand(value)
        self.credentials = creds
        self.loads = [self._expand(c).partition(":")[::2] for c in self.unit["Service"].get("LoadCredential", [])]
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

    def _expand(self, text: str) -> str:
        for spec, value in self.expand.items():
            text = text.replace(spec, value)
        return text

    def _load_credentials(self) -> None:
        """Copies of the unit's LoadCredential= files, readable by its user only, as systemd makes %d."""
        self.credentials.mkdir(parents=True, exist_ok=True)
        for cred, source in self.loads:
            shutil.copyfile(source, self.credentials / cred)
        if os.geteuid() == 0:
            uid, gid = self.user[1:] if self.as_user else (0, 0)
            for path in (self.credentials, *self.credentials.iterdir()):
                os.chown(path, uid, gid)
        for path in self.credentials.iterdir():
            path.chmod(0o400)
        self.credentials.chmod(0o500)

    def start(self) -> UnitProcess:
        for pre in self.pre:  # "+": as root, with full privileges, before the main command
            assert pre[0].startswith("+"), pre
            if "--owner" in pre:  # the unit's user does not exist here: whoever runs the main command
                pre[pre.index("--owner") + 1] = self.user[0] if self.as_user else "root"
            res = subprocess.run(
                [pre[0][1:], *pre[1:]],
                cwd=one(self.unit, "Service", "WorkingDirectory"),
                env=self.env,
                capture_output=True,
                text=True,
            )
            assert res.returncode == 0, res.stdout + res.stderr
        if self.loads:
            self._load_credentials()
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
        assert (deployed["state"] / "fgc" / "broker" / "mosquitto.conf").exists()  # its StateDirectory
        store = deployed["state"] / "fgc" / "credentials"
        assert {p.name for p in store.iterdir()} >= {"scheduler.password", "replay.password"}
        assert store.stat().st_mode & 0o077 == 0  # the store is its owner's only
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


def test_the_example_rig_file_uses_the_paths_the_units_make():
    """config/rig.example.toml is what install.sh copies: its writable paths must be the ones the units
    make and may write (the spool on /run, not the world-writable /dev/shm; each state directory)."""
    with open(REPO / "config" / "rig.example.toml", "rb") as f:
        cfg = tomllib.load(f)
    assert cfg["camera_service"]["spool_dir"] == cfg["encoder_worker"]["spool_dir"] == confinement.SPOOL
    assert cfg["recorder"]["db_path"].startswith("/var/lib/fgc/recorder/")  # fgc-recorder's StateDirectory
    assert cfg["mosquitto"]["dir"] == "/var/lib/fgc/broker"
    assert cfg["mosquitto"]["tls_dir"] == confinement.TLS_STORE
    assert cfg["broker"]["credentials_dir"] == confinement.CREDENTIALS_STORE
    assert cfg["encoder_worker"]["output_dir"] == cfg["recorder"]["output_dir"] == "/srv/fgc/data"  # DATA_ROOT
    tmpfiles = deploy_units.render_tmpfiles()
    assert f"d {confinement.SPOOL} 2770 fgc-camera_service fgc-spool" in tmpfiles
