"""Who each program of the roster runs as and what it may touch (`CONFINEMENT`), and `make run`'s users.

Identity (docs/security.md, "OS users"): every program is its own system user `fgc-<name>` (from
`fgc.sysusers`), in group `fgc` (reads the rig file); sharing is by group: `fgc-spool` (the
camera-service writes frames, the encoder-workers delete them), `fgc-data` (the encoder-workers write
images, the recorder's retention deletes them, the dashboard reads them), the recorder's own group
(the dashboard reads the event store).

This is the half a running rig needs: `deploy/scripts/run.sh` runs `python -m fgc_common.confinement
make-run-env` as root (the users made by systemd-sysusers from `render_sysusers`, the directories each
program writes handed to it), also from an installed tree, and `fgc_common.provision make-run` stages
each program's identity for its user. The systemd units, targets, tmpfiles and supervisord.conf are
rendered from the same table by the contract tooling (`fgc_contracts.deploy_units`, `make generate`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from . import registry

CREDENTIALS_STORE = "/var/lib/fgc/credentials"  # root-only (0700): every password, made by the broker unit
TLS_STORE = "/var/lib/fgc/tls"  # root-only: the CA key, the server certificate and key
SPOOL = "/run/fgc/spool"  # tmpfs; fgc.tmpfiles makes it at boot, owned by the camera-service
GROUP_CONFIG, GROUP_SPOOL, GROUP_DATA = "fgc", "fgc-spool", "fgc-data"


def os_user(name: str) -> str:
    """The system user a program runs as."""
    return f"fgc-{name}"


def env_user(name: str) -> str:
    """The run.sh variable holding the OS user a program runs as."""
    return f"FGC_USER_{name.upper()}"


@dataclass(frozen=True)
class Confinement:
    """What one program may touch beyond the shared hardening."""

    groups: tuple[str, ...] = ()  # supplementary groups (besides `fgc`)
    run_as: str = ""  # another program's user ("" = its own): the simulator stands in at the gateway's end
    state: bool = False  # a private StateDirectory=fgc/<name>
    runtime: str = ""  # a RuntimeDirectory= under /run (kept across restarts)
    writes: tuple[str, ...] = ()  # ReadWritePaths=
    ip_allow: str = "localhost"  # IPAddressAllow= (IPAddressDeny=any is shared)
    devices: tuple[str, ...] = ()  # DeviceAllow= (DevicePolicy=closed is shared); any = no PrivateDevices
    families: str = "AF_UNIX AF_INET AF_INET6"
    memory_max: str = "512M"
    tasks_max: int = 64
    mdwe: bool = True  # MemoryDenyWriteExecute: no memory both writable and executable
    syscalls_back: tuple[str, ...] = ()  # system calls of @privileged it needs after all
    umask: str = "0027"
    why: tuple[str, ...] = ()  # comment lines for the unit


CONFINEMENT: dict[str, Confinement] = {
    "broker": Confinement(
        state=True,
        ip_allow="localhost @REMOTE_NET@",
        memory_max="1G",
        tasks_max=16,
        why=(
            "the TLS listener serves remote operators on the field LAN (@REMOTE_NET@); the password",
            "listener is loopback only; max_queued_bytes bounds each offline session's queue at 256 MiB",
        ),
    ),
    "motor_sim": Confinement(
        run_as="motor_gateway",
        runtime="fgc/motor",
        devices=("/dev/ptmx rw", "char-pts rw"),
        memory_max="256M",
        why=(
            "the firmware emulator at the other end of the gateway's line: a pty is its owner's only,",
            "so it runs as the gateway's user (simulation only)",
        ),
    ),
    "cameras": Confinement(
        families="AF_UNIX AF_INET AF_INET6 AF_NETLINK",  # fake-cameras.sh lists lo's addresses (ip)
        syscalls_back=("capset",),  # ip drops its capabilities first, and fails when it cannot
        memory_max="512M",
        tasks_max=32,
        why=("Aravis' fake cameras, simulation only: four processes on 127.0.0.1-4",),
    ),
    "motor_gateway": Confinement(
        groups=("dialout",),
        runtime="fgc/motor",
        devices=("char-ttyUSB rw", "char-ttyACM rw", "char-pts rw"),
        memory_max="256M",
        why=("the serial port: /dev/ttyUSB*, /dev/ttyACM* (group dialout), or the simulator's pty",),
    ),
    "scheduler": Confinement(memory_max="256M"),
    "camera_service": Confinement(
        groups=(GROUP_SPOOL,),
        writes=(SPOOL,),
        ip_allow="localhost @CAMERA_NET@",
        families="AF_UNIX AF_INET AF_INET6 AF_NETLINK",
        memory_max="1G",
        tasks_max=128,
        why=(
            "writes frames to " + SPOOL + " (its own, group fgc-spool); GigE Vision is UDP to the cameras",
            "on @CAMERA_NET@ (broadcast discovery included); Aravis lists interfaces over netlink",
        ),
    ),
    "encoder_worker": Confinement(
        groups=(GROUP_SPOOL, GROUP_DATA),
        writes=(SPOOL, "@DATA_ROOT@"),
        memory_max="2G",
        umask="0007",
        why=(
            "deletes encoded frames from the spool; writes images under @DATA_ROOT@: directories group-",
            "writable (UMask 0007, files 0640) so the recorder's retention can delete from them",
        ),
    ),
    "recorder": Confinement(
        groups=(GROUP_DATA,),
        state=True,
        writes=("@DATA_ROOT@",),
        memory_max="1G",
        why=("the event store in /var/lib/fgc/recorder; retention deletes images under @DATA_ROOT@",),
    ),
    "dashboard": Confinement(
        groups=(GROUP_DATA, os_user("recorder")),
        state=True,
        ip_allow="localhost @REMOTE_NET@",
        memory_max="1G",
        why=(
            "reads the event store (group fgc-recorder) and the images (fgc-data); serves the field LAN;",
            "its login password lives in its own state directory, its TLS key comes as a credential",
        ),
    ),
    "uplink": Confinement(
        groups=(GROUP_DATA, os_user("recorder")),
        state=True,
        ip_allow="localhost @SITE_NET@",
        why=(
            "reads the event store (group fgc-recorder) and the images (fgc-data) and ships them to the site",
            "(PostgreSQL, S3) across the WAN at @SITE_NET@; its own state database in its state directory;",
            "optional: `systemctl enable --now fgc-uplink.service` on a rig whose config has an [uplink] table",
        ),
    ),
}


def render_sysusers() -> str:
    lines = [
        '# systemd-sysusers(8): one system user a program of the rig (docs/security.md, "OS users").',
        "# Generated by `make generate` from services/fgc_common/registry.py: do not edit by hand.",
        f"g {GROUP_CONFIG} -",
        f"g {GROUP_SPOOL} -",
        f"g {GROUP_DATA} -",
    ]
    for svc in registry.SERVICES:
        c = CONFINEMENT[svc.name]
        if c.run_as:
            continue
        lines.append(f'u {os_user(svc.name)} - "fgc {svc.name}" - -')
        lines += [f"m {os_user(svc.name)} {g}" for g in (GROUP_CONFIG, *c.groups)]
    return "\n".join(lines) + "\n"


def program_users() -> dict[str, str]:
    """Each supervisord program's OS user when `make run` is root: its own, or whose it stands in for."""
    return {s.name: os_user(CONFINEMENT[s.name].run_as or s.name) for s in registry.SERVICES}


# ---- make run as root: every program its own OS user ---------------------------------------------


def _sh(*argv: str, user: str | None = None, cwd: str | None = None) -> bool:
    import subprocess

    if user is not None:
        argv = ("runuser", "-u", user, "--", *argv)
    return subprocess.run(argv, capture_output=True, cwd=cwd).returncode == 0


def _own(path: Path, user: str, group: str, mode: int, recursive: bool = False, file_mode: int = 0o640) -> None:
    import grp
    import pwd

    uid, gid = pwd.getpwnam(user).pw_uid, grp.getgrnam(group).gr_gid
    path.mkdir(parents=True, exist_ok=True)
    for p in [path, *(path.rglob("*") if recursive else ())]:
        os.lchown(p, uid, gid)
        if not p.is_symlink():
            p.chmod(mode if p.is_dir() else file_mode)


def prepare_make_run(root: Path, run_dir: Path, config: Path, python: str) -> dict[str, str]:
    """As root: the fgc-* users, the directories each program writes handed to it, and the environment
    run.sh exports (FGC_USER_<PROGRAM>, paths moved where their program may write). Empty when a
    program's user cannot run this checkout (a clone inside a private directory): then every program
    runs as root, as before. The config's own paths stay where they are; only those under run/ that
    a program must write next to others' files move into a directory of its own."""
    import subprocess
    import sys
    import tempfile
    import tomllib

    # before any user is made for nothing: can others run this checkout at all? (the rig file may be
    # readable by group fgc only, as an installed one is)
    if not _sh(python, "-c", "import fgc_common", user="nobody", cwd=str(root)):
        print(f"make run: other users cannot run {python} in {root}: every program runs as root", file=sys.stderr)
        return {}
    probe = f"import fgc_common; open({str(config)!r}).close()"
    with tempfile.NamedTemporaryFile("w", suffix=".conf") as f:
        f.write(render_sysusers())
        f.flush()
        subprocess.run(["systemd-sysusers", f.name], check=True, capture_output=True)
    users = program_users()
    for user in sorted(set(users.values())):
        if not _sh(python, "-c", probe, user=user, cwd=str(root)):
            print(f"make run: {user} cannot run {root} or read {config}: every program runs as root", file=sys.stderr)
            return {}
    with open(config, "rb") as fh:
        cfg = tomllib.load(fh)

    def path(table: str, key: str, default: str) -> Path:
        value = os.environ.get(f"FGC_{table.upper()}__{key.upper()}") or cfg.get(table, {}).get(key) or default
        return (root / value) if not os.path.isabs(value) else Path(value)

    env = {env_user(name): user for name, user in users.items()}
    spools = {path("camera_service", "spool_dir", "run/spool"), path("encoder_worker", "spool_dir", "run/spool")}
    for spool in spools:
        _own(spool, os_user("camera_service"), GROUP_SPOOL, 0o2770, recursive=True)
    _own(path("encoder_worker", "output_dir", "data"), os_user("encoder_worker"), GROUP_DATA, 0o2770, recursive=True)
    # the event store in a directory of the recorder's (the dashboard reads it: group fgc-recorder)
    db = path("recorder", "db_path", "run/events.sqlite")
    store = run_dir / "recorder"
    _own(store, os_user("recorder"), os_user("recorder"), 0o750)
    if db.parent != store:
        for old in db.parent.glob(db.name + "*"):
            old.rename(store / old.name)
    _own(store, os_user("recorder"), os_user("recorder"), 0o750, recursive=True)
    env["FGC_RECORDER__DB_PATH"] = str(store / db.name)
    # the simulator's pty link, where the gateway's user (both run as it) may write
    motor = run_dir / "motor"
    _own(motor, os_user("motor_gateway"), os_user("motor_gateway"), 0o750)
    pty = path("motor_sim", "pty_link", "run/motor-sim.pty")
    if "motor_sim" in cfg and str(path("motor_gateway", "port", "")) == str(pty):
        env["FGC_MOTOR_SIM__PTY_LINK"] = env["FGC_MOTOR_GATEWAY__PORT"] = str(motor / pty.name)
    # the dashboard's login file in a directory of its own (kept: the password stays the same)
    login_dir = run_dir / "dashboard"
    _own(login_dir, os_user("dashboard"), os_user("dashboard"), 0o700)
    login = path("dashboard", "login_password_file", "run/credentials/dashboard_login.password")
    if login.parent != login_dir and login.exists() and not (login_dir / login.name).exists():
        (login_dir / login.name).write_bytes(login.read_bytes())
    _own(login_dir, os_user("dashboard"), os_user("dashboard"), 0o700, recursive=True, file_mode=0o600)
    env["FGC_DASHBOARD__LOGIN_PASSWORD_FILE"] = str(login_dir / login.name)
    # the fake cameras' extra loopback addresses need root, as the cameras unit's ExecStartPre
    for i in (2, 3, 4):
        _sh("ip", "addr", "add", f"127.0.0.{i}/8", "dev", "lo")
    return env


def main(argv: list[str] | None = None) -> int:
    """`python -m fgc_common.confinement make-run-env ROOT RUN_DIR CONFIG PYTHON`: prints the
    `export` lines run.sh evaluates (see prepare_make_run); nothing when not root."""
    import shlex
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 5 or args[0] != "make-run-env":
        print(main.__doc__, file=sys.stderr)
        return 2
    root, run_dir, config, python = Path(args[1]), Path(args[2]), Path(args[3]), args[4]
    env = prepare_make_run(root, run_dir, config, python) if os.geteuid() == 0 else {}
    for key, value in env.items():
        print(f"export {key}={shlex.quote(value)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
