"""How each program of the roster is run and confined: the systemd units and `make run`'s supervisord.conf.

Both are rendered from `registry.SERVICES` (who the programs are) and `CONFINEMENT` below (what each
one may touch), by `make generate`; a test fails when a committed file is stale. What every unit
shares (restart policy, sandbox, system-call filter) is one drop-in, `deploy/systemd/fgc-.service.d/
10-hardening.conf`, which systemd applies to every `fgc-*.service`; a unit file holds only what is
its own: its command, its OS user, the credentials it may read, its paths, devices and addresses.

Identity (docs/security.md, "OS users"): every program is its own system user `fgc-<name>` (from
`fgc.sysusers`), in group `fgc` (reads the rig file); each unit gets only its own broker passwords,
copied by systemd from the root-only `/var/lib/fgc/credentials` into its private credentials
directory (`LoadCredential=`, `$CREDENTIALS_DIRECTORY`, `%d`). Sharing is by group: `fgc-spool` (the
camera-service writes frames, the encoder-workers delete them), `fgc-data` (the encoder-workers write
images, the recorder's retention deletes them, the dashboard reads them), the recorder's own group
(the dashboard reads the event store).

Placeholders the installer fills (deploy/systemd/install.sh): @PREFIX@ @CONFIG@ @DATA_ROOT@
@CAMERA_NET@ (addresses the camera-service may reach besides loopback) @REMOTE_NET@ (the field LAN
the broker's TLS listener and the dashboard serve).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from . import access, registry

CREDENTIALS_STORE = "/var/lib/fgc/credentials"  # root-only (0700): every password, made by the broker unit
TLS_STORE = "/var/lib/fgc/tls"  # root-only: the CA key, the server certificate and key
# the same in a unit: %S is systemd's state directory root, /var/lib
UNIT_CREDENTIALS, UNIT_TLS = "%S/fgc/credentials", "%S/fgc/tls"
SPOOL = "/run/fgc/spool"  # tmpfs; fgc.tmpfiles makes it at boot, owned by the camera-service
GROUP_CONFIG, GROUP_SPOOL, GROUP_DATA = "fgc", "fgc-spool", "fgc-data"


def os_user(name: str) -> str:
    """The system user a program runs as."""
    return f"fgc-{name}"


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

# the dashboard's TLS pair when it serves beyond loopback: the rig's server certificate (make certs)
DASHBOARD_TLS = ("server.crt", "server.key")
UNIT_DIR = "deploy/systemd"


def unit_name(svc: registry.Service) -> str:
    """fgc-<name>.service; a scaled service is a template, one instance a replica (fgc-encoder_worker@0)."""
    return f"fgc-{svc.name}@.service" if svc.scaled else f"fgc-{svc.name}.service"


def enabled_name(svc: registry.Service) -> str:
    """The unit a target starts: a scaled service's first replica."""
    return f"fgc-{svc.name}@0.service" if svc.scaled else f"fgc-{svc.name}.service"


def _credentials(svc: registry.Service) -> list[str]:
    if svc.scaled:  # the replica's own identity only
        users = [f"{svc.name}_%i", *(u for u, _ in svc.extra_users)]
    else:
        users = access.process_users(svc.name)
    lines = [f"LoadCredential={u}.password:{UNIT_CREDENTIALS}/{u}.password" for u in users]
    if svc.name == "dashboard":
        lines += [f"LoadCredential={f}:{UNIT_TLS}/{f}" for f in DASHBOARD_TLS]
    return lines


def render_unit(svc: registry.Service) -> str:
    c = CONFINEMENT[svc.name]
    user = os_user(c.run_as or svc.name)
    head = [
        f"# systemd unit {unit_name(svc)} of the fgc rig (docs/deploy.md). Generated by `make generate` from",
        "# services/fgc_common/registry.py (SERVICES) and deploy_units.py (CONFINEMENT): do not edit by hand.",
        "# What every fgc unit shares (restart policy, sandbox, system calls) is in fgc-.service.d/10-hardening.conf.",
        "[Unit]",
        f"Description=fgc {svc.name}: {svc.summary}" + (" (replica %i)" if svc.scaled else ""),
        "Documentation=file://@PREFIX@/docs/deploy.md",
    ]
    if svc.name == "broker":
        head += [
            "PartOf=fgc.target",
            "# Debian's own mosquitto.service would want the same port",
            "Conflicts=mosquitto.service",
        ]
    elif svc.simulator:
        head += ["PartOf=fgc-sim.target"]
    else:
        after = ["fgc-broker.service"]
        after += {"motor_gateway": ["fgc-motor_sim.service"], "camera_service": ["fgc-cameras.service"]}.get(
            svc.name, []
        )
        after += ["network-online.target"] if svc.name == "camera_service" else []
        head += [f"After={' '.join(after)}", "Wants=fgc-broker.service", "PartOf=fgc.target"]
    body = ["", "[Service]"]
    if svc.notify:
        body += ["Type=notify", "NotifyAccess=main"]
        if svc.name == "broker":
            body += ["# mosquitto sends READY=1 itself once it listens; it has no watchdog of its own"]
        else:
            body += [
                "# WATCHDOG=1 comes at least every 5 s while the bus is connected and the main loop beats",
                "WatchdogSec=30",
            ]
    else:
        body += ["Type=exec"]
    body += [
        f"ExecStart=@PREFIX@/{svc.command}",
        "WorkingDirectory=@PREFIX@",
        "Environment=FGC_CONFIG=@CONFIG@",
        "Environment=PYTHONUNBUFFERED=1",
        f"User={user}",
        f"Group={user}",
        f"SupplementaryGroups={' '.join((GROUP_CONFIG, *c.groups))}",
    ]
    if svc.name == "broker":
        body += [
            "# as root (+) before it starts: every password (root-only store), the hashed password files, the ACL,",
            "# the certificates (renewed before they lapse) and mosquitto.conf, handed to fgc-broker",
            "Environment=FGC_MOSQUITTO__DIR=%S/fgc/broker",
            f"Environment=FGC_MOSQUITTO__TLS_DIR={UNIT_TLS}",
            f"Environment=FGC_BROKER__CREDENTIALS_DIR={UNIT_CREDENTIALS}",
            "Environment=FGC_BROKER_CONF=%S/fgc/broker/mosquitto.conf",
            f"ExecStartPre=+@PREFIX@/.venv/bin/python -m fgc_common.provision broker --owner {user}",
        ]
    creds = _credentials(svc)
    if creds:
        body += [
            "# its own broker password(s), and nothing else: readable only by this unit's process (docs/security.md)",
            *creds,
            "Environment=FGC_BROKER__CREDENTIALS_DIR=%d",
        ]
    if svc.scaled:
        body += [f"Environment=FGC_{svc.name.upper()}__INSTANCE=%i"]
    if svc.name == "dashboard":
        body += [
            "# its operator login password, written on first start where only it can write",
            "Environment=FGC_DASHBOARD__LOGIN_PASSWORD_FILE=%S/fgc/dashboard/login.password",
            "# HTTPS with the rig's server certificate (the broker's, renewed at its start): the login never in clear",
            *(f"Environment=FGC_DASHBOARD__TLS_{k}=%d/{f}" for k, f in zip(("CERT", "KEY"), DASHBOARD_TLS)),
        ]
    if svc.name == "uplink":
        body += [
            "# what it has confirmed and announced: its own state database, in its state directory",
            "Environment=FGC_UPLINK__STATE_PATH=%S/fgc/uplink/uplink.sqlite",
        ]
    if svc.name == "cameras":
        body += [
            '# the extra loopback addresses need root: added before the cameras start ("+": full privileges)',
            "ExecStartPre=+/bin/sh -c 'for i in 2 3 4; do ip addr add 127.0.0.$i/8 dev lo 2>/dev/null || true; done'",
        ]
    body += [f"# {line}" for line in c.why]
    if c.state:
        body += [f"StateDirectory=fgc/{svc.name}", "StateDirectoryMode=0750"]
    if c.runtime:
        body += [f"RuntimeDirectory={c.runtime}", "RuntimeDirectoryMode=0750", "RuntimeDirectoryPreserve=yes"]
    if c.writes:
        body += [f"ReadWritePaths={' '.join(c.writes)}"]
    body += [
        f"RestartSec={2 if svc.name == 'broker' else 5}",
        f"UMask={c.umask}",
        f"IPAddressAllow={c.ip_allow}",
        f"RestrictAddressFamilies={c.families}",
        # no device but the pseudo ones (DevicePolicy=closed), unless it names one
        f"PrivateDevices={'no' if c.devices else 'yes'}",
        *(f"DeviceAllow={d}" for d in c.devices),
        f"MemoryDenyWriteExecute={'yes' if c.mdwe else 'no'}",
        # what a system service calls, nothing privileged (the order matters: an allow list first)
        "SystemCallFilter=@system-service",
        "SystemCallFilter=~@privileged",
        *([f"SystemCallFilter={' '.join(c.syscalls_back)}"] if c.syscalls_back else []),
        f"MemoryMax={c.memory_max}",
        f"TasksMax={c.tasks_max}",
    ]
    return "\n".join([*head, *body]) + "\n"


def render_target(simulation: bool) -> str:
    rig = [enabled_name(s) for s in registry.SERVICES if not s.simulator and not s.optional]
    if simulation:
        wants = ["fgc.target", *(enabled_name(s) for s in registry.SERVICES if s.simulator)]
        lines = [
            "# systemd target fgc-sim.target: the rig plus its simulators (motor firmware on a pty, fake cameras):",
            "# a rig computer without hardware, for a bench test. A real rig enables fgc.target only.",
            "# Generated by `make generate` from services/fgc_common/registry.py: do not edit by hand.",
            "[Unit]",
            "Description=fgc rig in simulation: fgc.target plus motor-sim and fake cameras",
            "Documentation=file://@PREFIX@/docs/deploy.md",
            f"Wants={' '.join(wants)}",
        ]
    else:
        lines = [
            "# systemd target fgc.target: the rig (broker and every service). `systemctl enable --now fgc.target`.",
            "# Generated by `make generate` from services/fgc_common/registry.py: do not edit by hand.",
            "[Unit]",
            "Description=fgc rig: broker and services",
            "Documentation=file://@PREFIX@/docs/deploy.md",
            f"Wants={' '.join(rig)}",
            "After=network-online.target",
            "Wants=network-online.target",
        ]
    return "\n".join([*lines, "", "[Install]", "WantedBy=multi-user.target"]) + "\n"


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


def render_tmpfiles() -> str:
    return (
        "\n".join(
            [
                "# systemd-tmpfiles(8): the directories programs share (made at boot and by the installer).",
                "# Generated by `make generate` from services/fgc_common/deploy_units.py: do not edit by hand.",
                "d /run/fgc 0755 root root -",
                "# the frame spool: the camera-service's, group-writable (setgid) for the encoder-workers that delete",
                f"d {SPOOL} 2770 {os_user('camera_service')} {GROUP_SPOOL} -",
                "d /var/lib/fgc 0755 root root -",
                f"d {CREDENTIALS_STORE} 0700 root root -",
                f"d {TLS_STORE} 0700 root root -",
                "# the images: the encoder-workers write, the recorder's retention deletes, the dashboard reads",
                "d @DATA_ROOT@ 0755 root root -",
                f"d @DATA_ROOT@/data 2770 {os_user('encoder_worker')} {GROUP_DATA} -",
            ]
        )
        + "\n"
    )


def targets() -> dict[str, str]:
    """Every generated file under deploy/systemd, relative to the repository."""
    out = {f"{UNIT_DIR}/{unit_name(s)}.in": render_unit(s) for s in registry.SERVICES}
    out[f"{UNIT_DIR}/fgc.target.in"] = render_target(False)
    out[f"{UNIT_DIR}/fgc-sim.target.in"] = render_target(True)
    out[f"{UNIT_DIR}/fgc.sysusers.in"] = render_sysusers()
    out[f"{UNIT_DIR}/fgc.tmpfiles.in"] = render_tmpfiles()
    out[SUPERVISOR_CONF] = render_supervisord()
    return out


# ---- make run: supervisord.conf ------------------------------------------------------------------

SUPERVISOR_CONF = "deploy/supervisor/supervisord.conf"
SUPERVISOR_HEAD = """\
; The whole rig as local processes under supervisord: `make run` (deploy/scripts/run.sh).
; Generated by `make generate` from services/fgc_common/registry.py (SERVICES) and
; services/fgc_common/deploy_units.py: do not edit by hand.
; Values come from the environment run.sh sets: FGC_ROOT (the checkout), FGC_RUN_DIR (run/),
; FGC_PYTHON (the venv's python), FGC_USER (whoever runs it), FGC_USER_<PROGRAM> (the OS user each
; program runs as: its own fgc-<name> when make run is root, else FGC_USER), FGC_SUPERVISOR_SECRET (the
; control socket's password, kept in run/supervisor.secret), FGC_SIMULATE (start the simulators: the
; config has a [motor_sim] table), FGC_CONFIG (the rig file, read by each service).
; Each program with a broker user reads its passwords from run/identity/<program>/, where run.sh puts
; copies of its own and nothing else (docs/security.md, "OS users").
;
; Restart policy, every program: a process that dies is started again at once; one that dies again
; within startsecs is retried after 1, 2, 3, ... s (supervisord's backoff) and given up after
; startretries ("gave up: ... FATAL" in the log) while the others keep running.
; Stop order (Ctrl-C, SIGTERM): the groups in priority order, highest first, each group's programs in
; parallel, each given stopwaitsecs before SIGKILL: services, then the simulators, then the broker,
; and the log listener last so the final lines still reach the terminal.

[supervisord]
nodaemon=true
user=%(ENV_FGC_USER)s            ; supervisord itself stays whoever started it; each program has its user=
silent=true                      ; its own log goes to the terminal through the listener below
logfile=%(ENV_FGC_RUN_DIR)s/logs/supervisord.log
logfile_maxbytes=10MB
logfile_backups=3
pidfile=%(ENV_FGC_RUN_DIR)s/supervisord.pid
childlogdir=%(ENV_FGC_RUN_DIR)s/logs
directory=%(ENV_FGC_ROOT)s
loglevel=info

[unix_http_server]
file=%(ENV_FGC_RUN_DIR)s/supervisor.sock
chmod=0700
username=fgc
password=%(ENV_FGC_SUPERVISOR_SECRET)s

[rpcinterface:supervisor]
supervisor.rpcinterface_factory = supervisor.rpcinterface:make_main_rpcinterface

[supervisorctl]
serverurl=unix://%(ENV_FGC_RUN_DIR)s/supervisor.sock
username=fgc
password=%(ENV_FGC_SUPERVISOR_SECRET)s
"""

SUPERVISOR_LISTENER = """
; Every program's output to the terminal, each line prefixed with the program's name (honcho's look).
[eventlistener:logs]
command=%(ENV_FGC_PYTHON)s %(ENV_FGC_ROOT)s/deploy/supervisor/prefix_logs.py
directory=%(ENV_FGC_ROOT)s
events=PROCESS_LOG,PROCESS_STATE,TICK_5
buffer_size=10000
priority=1
autorestart=true
stopwaitsecs=5
stderr_logfile=/dev/stdout
stderr_logfile_maxbytes=0
stdout_logfile=NONE
"""


def supervisor_command(svc: registry.Service) -> str:
    cmd = svc.command
    if cmd.startswith(".venv/bin/python "):
        return "%(ENV_FGC_PYTHON)s " + cmd.removeprefix(".venv/bin/python ")
    return "%(ENV_FGC_ROOT)s/" + cmd


def env_user(name: str) -> str:
    """The run.sh variable holding the OS user a program runs as."""
    return f"FGC_USER_{name.upper()}"


def render_supervisord() -> str:
    services = [s for s in registry.SERVICES if s.bus_user]
    sims = [s for s in registry.SERVICES if s.simulator]
    out = [
        SUPERVISOR_HEAD,
        "; Stopped first, in parallel; started last (start order does not matter: each one retries the broker).",
        "[group:services]",
        f"programs={','.join(s.name for s in services)}",
        "priority=300",
        "",
        "; Stopped after the services, so the camera-service and the gateway do not see their hardware vanish.",
        "[group:simulators]",
        f"programs={','.join(s.name for s in sims)}",
        "priority=200",
        SUPERVISOR_LISTENER,
    ]
    priority = {"broker": 100}
    for i, s in enumerate(sims):
        priority[s.name] = 200 + 10 * i
    for i, s in enumerate(services):
        priority[s.name] = 300 + 10 * i
    for s in registry.SERVICES:
        run_as = CONFINEMENT[s.name].run_as or s.name
        block = [f"; {s.summary}", f"[program:{s.name}]", f"command={supervisor_command(s)}"]
        if s.simulator:
            block.append("autostart=%(ENV_FGC_SIMULATE)s         ; only for a config with a [motor_sim] table")
        if s.optional:
            block.append(f"autostart=%(ENV_FGC_{s.name.upper()})s         ; only for a config with an [{s.name}] table")
        block += [
            f"priority={priority[s.name]}",
            f"user=%(ENV_{env_user(run_as)})s",
            f"umask={CONFINEMENT[s.name].umask}",
            f"stopwaitsecs={15 if s.bus_user else 10}",
            f"stdout_logfile=%(ENV_FGC_RUN_DIR)s/logs/{s.name}.log",
            "directory=%(ENV_FGC_ROOT)s",
        ]
        if s.bus_user:
            block.append(f'environment=FGC_BROKER__CREDENTIALS_DIR="%(ENV_FGC_RUN_DIR)s/identity/{s.name}"')
        block += [
            "autorestart=true",
            "startsecs=5",
            "startretries=5",
            "stopsignal=TERM",
            "stopasgroup=true",
            "killasgroup=true",
            "redirect_stderr=true",
            "stdout_logfile_maxbytes=20MB",
            "stdout_logfile_backups=5",
            "stdout_events_enabled=true",
        ]
        out += ["", *block]
    return "\n".join(out) + "\n"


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

    env = {f"FGC_USER_{name.upper()}": user for name, user in users.items()}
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
    """`python -m fgc_common.deploy_units make-run-env ROOT RUN_DIR CONFIG PYTHON`: prints the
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
