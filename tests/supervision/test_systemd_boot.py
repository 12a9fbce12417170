"""The systemd units under a real systemd: `install.sh install` (SIM=1) into a container booted with
systemd as PID 1 (tests/supervision/systemd_box.py), fgc-sim.target started by the boot itself.

What only a real systemd shows: every program runs as its own OS user with its sandbox applied
(system-call filter, MemoryDenyWriteExecute, ProtectProc, DevicePolicy, IPAddressDeny), and still a
frame goes from the fake cameras through every unit to a stored image; each unit's credentials
directory holds its own passwords only, and as each service's OS user every other credential is
unreadable; the dashboard writes its login file; the recorder (and no other) may delete images; the
`systemd-analyze security` exposure of every unit.
"""

from __future__ import annotations

import shlex
import tomllib

import pytest

from fgc_common import access, confinement, registry
from fgc_contracts import deploy_units
from tests.harness.broker import REPO
from tests.harness.rigconfig import SIM_CONFIG, deep_merge, dump_toml
from tests.harness.wait import wait_until

from .systemd_box import SystemdBox, unavailable

pytestmark = [pytest.mark.integration, pytest.mark.timeout(900)]

BINARY = REPO / "build" / "camera_service" / "fgc-camera-service"
PREFIX, CONFIG, DATA_ROOT = "/opt/fgc", "/etc/fgc/rig.toml", "/srv/fgc"
# what fgc.target and fgc-sim.target start; the optional units (the uplink) only on a rig with their table
UNITS = {s.name: deploy_units.enabled_name(s) for s in registry.SERVICES if not s.optional}
OPTIONAL_UNITS = {s.name: deploy_units.enabled_name(s) for s in registry.SERVICES if s.optional}
EXPOSURE_MAX = 2.0  # systemd-analyze's scale: 0 (locked down) .. 10 (unrestricted); was 3.4-3.7 before


def rig_config() -> dict:
    with open(SIM_CONFIG, "rb") as f:
        cfg = tomllib.load(f)
    pty = "/run/fgc/motor/motor-sim.pty"
    return deep_merge(
        cfg,
        {
            "motor_sim": {"pty_link": pty},
            "motor_gateway": {"port": pty},
            "scheduler": {"interval_s": 1.0},
            "camera_service": {"spool_dir": confinement.SPOOL},
            "encoder_worker": {"spool_dir": confinement.SPOOL, "output_dir": f"{DATA_ROOT}/data"},
            "recorder": {"db_path": "/var/lib/fgc/recorder/events.sqlite", "output_dir": f"{DATA_ROOT}/data"},
        },
    )


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    reason = unavailable() or (None if BINARY.exists() else f"{BINARY} not built (make build)")
    if reason:
        pytest.skip(reason)
    b = SystemdBox(tmp_path_factory.mktemp("systemd-box")).mount()
    try:
        b.path(CONFIG).parent.mkdir(parents=True, exist_ok=True)
        b.path(CONFIG).write_text(dump_toml(rig_config()))
        env = {"PREFIX": PREFIX, "CONFIG": CONFIG, "DATA_ROOT": DATA_ROOT, "SIM": "1", "HOME": "/root"}
        res = b.chroot("deploy/systemd/install.sh install", cwd=str(REPO), env=env, timeout=600)
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        b.boot()
        yield b
    finally:
        b.stop()


def main_pid(box: SystemdBox, unit: str) -> int:
    return int(box.run(["systemctl", "show", "-P", "MainPID", unit]).stdout.strip() or 0)


def wait_active(box: SystemdBox, unit: str) -> None:
    def active() -> bool:
        state = box.run(["systemctl", "is-active", unit]).stdout.strip()
        assert state not in ("failed",), f"{unit} failed:\n{box.journal(unit)}"
        return state == "active" and main_pid(box, unit) > 0

    wait_until(active, 120, f"{unit} active", interval=0.5)


@pytest.fixture(scope="module")
def running(box):
    for unit in UNITS.values():
        wait_active(box, unit)
    return box


def test_the_optional_units_are_installed_but_not_started(running):
    assert OPTIONAL_UNITS
    for unit in OPTIONAL_UNITS.values():
        st = running.run(
            ["systemctl", "show", "--property=LoadState", "--property=ActiveState", "--value", unit]
        ).stdout.split()
        assert st == ["loaded", "inactive"], (unit, st)


def test_the_install_leaves_out_the_contract_tooling_and_the_test_double(running):
    services = running.path(f"{PREFIX}/services")
    assert (services / "fgc_common").is_dir() and (services / "scheduler").is_dir()
    assert not (services / "fgc_contracts").exists() and not (services / "fgc_testing").exists()


def test_every_program_runs_as_its_own_os_user(running):
    uids: dict[str, str] = {}
    for name, unit in UNITS.items():
        pid = main_pid(running, unit)
        uid = running.run(["stat", "-c", "%U", f"/proc/{pid}"]).stdout.strip()
        expected = confinement.program_users()[name]
        assert uid == expected, f"{unit} runs as {uid}, not {expected}"
        uids[name] = uid
    # one user a program, but the simulator, which stands in for the firmware at the gateway's end
    distinct = {u for n, u in uids.items() if n != "motor_sim"}
    assert len(distinct) == len(uids) - 1, uids


def test_a_frame_goes_through_every_unit_to_a_stored_image(running):
    data = running.path(f"{DATA_ROOT}/data")

    def stored():
        return list(data.rglob("*.jxl")) and list(data.rglob("*.json"))

    try:
        wait_until(stored, 180, "a stored image under the units' own users", interval=1.0)
    except AssertionError:
        raise AssertionError("\n".join(f"== {u}\n{running.journal(u, 20)}" for u in UNITS.values())) from None
    jxl = next(data.rglob("*.jxl"))
    owner = running.run(["stat", "-c", "%U:%G %a", "/" + jxl.relative_to(running.root).as_posix()])
    assert owner.stdout.split()[0] == f"{confinement.os_user('encoder_worker')}:{confinement.GROUP_DATA}"


def credential_files(box: SystemdBox) -> list[str]:
    """Every secret on the rig: the store, each unit's credentials, the CA and server keys, the login file."""
    out = box.run(
        [
            "sh",
            "-c",
            f"ls -d {confinement.CREDENTIALS_STORE}/* /run/credentials/fgc-*/* {confinement.TLS_STORE}/*.key "
            "/var/lib/fgc/dashboard/login.password /var/lib/fgc/broker/passwd*",
        ]
    )
    files = out.stdout.split()
    assert files, out.stderr
    return files


def own_credentials(name: str) -> set[str]:
    svc = registry.service(name)
    users = [f"{name}_0" if svc.scaled else name, *(u for u, _ in svc.extra_users)] if svc.bus_user else []
    unit = {**UNITS, **OPTIONAL_UNITS}[name]
    own = {f"/run/credentials/{unit}/{u}.password" for u in users}
    if name == "dashboard":
        own |= {f"/run/credentials/{unit}/{f}" for f in deploy_units.DASHBOARD_TLS}
        own.add("/var/lib/fgc/dashboard/login.password")
    if name == "broker":  # the hashed password files it serves (no password in them)
        own |= {"/var/lib/fgc/broker/passwd", "/var/lib/fgc/broker/passwd-remote"}
    return own


def test_each_unit_gets_only_its_own_passwords(running):
    for name, unit in UNITS.items():
        listing = running.run(["sh", "-c", f"ls /run/credentials/{unit}/ 2>/dev/null"]).stdout.split()
        got = {f"/run/credentials/{unit}/{f}" for f in listing}
        want = {p for p in own_credentials(name) if p.startswith("/run/credentials/")}
        assert got == want, (unit, sorted(got), sorted(want))
        if want:  # and the process finds them where its [broker] credentials_dir points
            env = running.run(["systemctl", "show", "-P", "Environment", unit]).stdout
            assert "FGC_BROKER__CREDENTIALS_DIR=%d" not in env  # systemd expanded it
            assert f"FGC_BROKER__CREDENTIALS_DIR=/run/credentials/{unit}" in env, env


def test_as_each_os_user_every_other_credential_is_unreadable(running):
    files = credential_files(running)
    store = [f for f in files if f.startswith(confinement.CREDENTIALS_STORE)]
    people = [f"{confinement.CREDENTIALS_STORE}/{u}.password" for u in ("replay", "operator", "viewer")]
    assert set(people) <= set(store), store
    assert f"{confinement.TLS_STORE}/ca.key" in files
    users = sorted(set(confinement.program_users().values()))
    for user in users:
        names = [n for n, u in confinement.program_users().items() if u == user]
        own = set().union(*(own_credentials(n) for n in names))
        probe = "; ".join(f"cat {shlex.quote(f)} >/dev/null 2>&1 && echo {shlex.quote(f)}" for f in files)
        readable = set(running.run(["sh", "-c", probe + "; true"], user=user).stdout.split())
        assert readable == own & set(files), (user, sorted(readable - own), sorted(own & set(files) - readable))


def test_the_dashboard_unit_writes_its_login_file(running):
    st = running.run(["stat", "-c", "%U %a", "/var/lib/fgc/dashboard/login.password"])
    assert st.returncode == 0, running.journal(UNITS["dashboard"])
    assert st.stdout.split() == [confinement.os_user("dashboard"), "600"]


def in_unit(box: SystemdBox, name: str, script: str):
    """`script` inside the unit's own mount namespace (its sandbox), as its user with its groups."""
    pid = main_pid(box, UNITS[name])
    user = confinement.program_users()[name]
    return box.run(
        [
            "nsenter",
            "-t",
            str(pid),
            "-m",
            "--",
            "setpriv",
            f"--reuid={user}",
            f"--regid={user}",
            "--init-groups",
            "sh",
            "-c",
            script,
        ]
    )


def test_only_the_recorder_may_delete_images(running):
    probe = f"{DATA_ROOT}/data/probe"
    made = running.run(
        ["sh", "-c", f"umask 0007; mkdir -p {probe} && echo x > {probe}/img.jxl"],
        user=confinement.os_user("encoder_worker"),
    )
    assert made.returncode == 0, made.stderr
    for name in ("scheduler", "dashboard", "camera_service"):
        res = in_unit(running, name, f"rm -f {probe}/img.jxl")
        assert res.returncode != 0, f"{name} could delete an image"
    res = in_unit(running, "recorder", f"rm {probe}/img.jxl")
    assert res.returncode == 0, res.stderr  # ReadWritePaths= and group fgc-data: retention can delete


def test_the_units_sandboxes_apply(running):
    pid = main_pid(running, UNITS["scheduler"])
    status = running.run(["cat", f"/proc/{pid}/status"]).stdout
    assert "Seccomp:\t2" in status, status  # the system-call filter is on
    assert "NoNewPrivs:\t1" in status and "CapEff:\t0000000000000000" in status
    # ProtectProc=invisible: a service sees no other process
    others = in_unit(running, "scheduler", f"test -e /proc/{main_pid(running, UNITS['recorder'])}")
    assert others.returncode != 0
    # IPAddressDeny=any with only localhost allowed: the kernel drops what goes elsewhere
    ip = running.run(["systemctl", "show", "-P", "IPAddressDeny", UNITS["scheduler"]]).stdout
    assert set(ip.split()) in ({"0.0.0.0/0", "::/0"}, {"any"}), ip


def test_systemd_analyze_security_exposure_of_every_unit(running, record_property):
    scores = {}
    for unit in (*UNITS.values(), *OPTIONAL_UNITS.values()):
        out = running.run(["systemd-analyze", "security", "--no-pager", unit]).stdout
        line = next(ln for ln in out.splitlines() if "Overall exposure level" in ln)
        scores[unit] = float(line.split(":")[1].split()[0])
    record_property("exposure", scores)
    print("\n".join(f"{u}: {s}" for u, s in scores.items()))
    assert all(s <= EXPOSURE_MAX for s in scores.values()), scores


def test_the_acl_gives_the_units_the_users_the_roster_names(running):
    acl = running.path("/var/lib/fgc/broker/acl").read_text()
    for user in access.users():
        assert f"\nuser {user}\n" in acl


def test_make_run_as_root_runs_each_program_as_its_own_user(running):
    """`make run` as root, on the same machine (its venv is one every user can run): supervisord gives
    every program its own OS user and each only its own passwords, and a frame still becomes an image."""
    b = running
    stopped = b.run(["systemctl", "stop", "fgc-sim.target", "fgc.target", *UNITS.values()], timeout=120)
    assert stopped.returncode == 0, stopped.stderr
    before = {p.name for p in b.path(f"{DATA_ROOT}/data").rglob("*.jxl")}
    env = f"FGC_CONFIG={CONFIG} FGC_RUN_DIR={PREFIX}/run"
    start = b.run(["sh", "-c", f"cd {PREFIX} && {env} setsid deploy/scripts/run.sh >{PREFIX}/run.log 2>&1 &"])
    assert start.returncode == 0, start.stderr
    wait_until(lambda: b.path(f"{PREFIX}/run/supervisor.sock").exists(), 120, "make run's supervisor", interval=0.5)

    def statuses() -> dict[str, str] | None:
        out = b.run(["sh", "-c", f"cd {PREFIX} && {env} deploy/scripts/ctl.sh status"]).stdout
        rows = dict(ln.split(None, 1) for ln in out.splitlines() if ln.strip())
        running_ = {n.split(":")[-1]: r for n, r in rows.items() if r.startswith("RUNNING")}
        return running_ if set(running_) >= set(UNITS) else None

    def logs() -> str:
        status = b.run(["sh", "-c", f"cd {PREFIX} && {env} deploy/scripts/ctl.sh status"]).stdout
        tails = [f"== {n}\n" + b.run(["tail", "-n", "15", f"{PREFIX}/run/logs/{n}.log"]).stdout for n in UNITS]
        return status + "\n".join(tails)

    try:
        rows = wait_until(statuses, 180, "every program RUNNING under make run", interval=1.0)
    except AssertionError:
        raise AssertionError(logs()) from None
    try:
        for name, row in ((n, r) for n, r in rows.items() if n in UNITS):  # not the log listener
            pid = row.split("pid ")[1].split(",")[0]
            owner = b.run(["stat", "-c", "%U", f"/proc/{pid}"]).stdout.strip()
            assert owner == confinement.program_users()[name], (name, owner)
        identity = f"{PREFIX}/run/identity"
        for name in access.SERVICES:
            mine = b.run(["ls", f"{identity}/{name}"], user=confinement.os_user(name))
            assert mine.returncode == 0 and mine.stdout.split(), (name, mine.stderr)
            for other in access.SERVICES:
                if other != name:
                    peek = b.run(["ls", f"{identity}/{other}"], user=confinement.os_user(name))
                    assert peek.returncode != 0, f"{name} can list {other}'s passwords"
            store = b.run(["ls", f"{PREFIX}/run/credentials"], user=confinement.os_user(name))
            assert store.returncode != 0, f"{name} can list the credential store"
        try:
            wait_until(
                lambda: {p.name for p in b.path(f"{DATA_ROOT}/data").rglob("*.jxl")} - before,
                180,
                "an image stored under make run's per-program users",
                interval=1.0,
            )
        except AssertionError:
            raise AssertionError(logs()) from None
    finally:
        b.run(["sh", "-c", f"cd {PREFIX} && {env} deploy/scripts/ctl.sh shutdown"], timeout=120)
