"""The scripts of the containers, exercised on the host with real processes, files and sockets: the staged
bus credentials (owners, modes, the broker's config), the camera-service's sim address move, the health
checks (heartbeat age, a listening socket of this process tree, GVCP discovery against a real fake camera).
"""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.harness.fake_cameras import camera_address

DOCKER = Path(__file__).resolve().parents[2] / "deploy" / "docker"


def run(script: str, *args: str, env: dict[str, str] | None = None, timeout: float = 20) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["bash", str(DOCKER / script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


# ---- compose-secrets.sh: the bus credentials staged for the containers ------------------------------------
def test_compose_secrets_stage_every_file_for_its_container_user(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("staging chowns to the containers' users: needs root")
    script = DOCKER.parent / "scripts" / "compose-secrets.sh"
    env = {
        **os.environ,
        "FGC_BROKER__CREDENTIALS_DIR": str(tmp_path / "credentials"),
        "FGC_COMPOSE_SECRETS": str(tmp_path / "secrets"),
        "FGC_BROKER_PORT": "19883",
    }
    done = subprocess.run(["bash", str(script)], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    broker, services = tmp_path / "secrets" / "broker", tmp_path / "secrets" / "services"
    conf = (broker / "mosquitto.conf").read_text()
    assert "listener 19883 127.0.0.1" in conf and "allow_anonymous false" in conf
    assert "password_file /etc/fgc/mosquitto/passwd" in conf and "acl_file /etc/fgc/mosquitto/acl" in conf
    assert "listener 8883" not in conf  # no TLS listener in compose unless asked for (docs/deploy.md)
    for f in ("passwd", "acl", "broker_health.password"):
        st = (broker / f).stat()
        assert (st.st_uid, st.st_gid, stat.S_IMODE(st.st_mode)) == (10002, 10002, 0o400), f
    assert "user broker_health" in (tmp_path / "secrets" / "mosquitto" / "acl").read_text()
    wanted = {"recorder", "scheduler", "motor_gateway", "camera_service", "dashboard", "dashboard_control"}
    wanted |= {"dashboard_login"} | {f"encoder_worker_{i}" for i in range(4)}
    assert {p.name.removesuffix(".password") for p in services.iterdir()} == wanted
    for p in services.iterdir():
        st = p.stat()
        assert (st.st_uid, stat.S_IMODE(st.st_mode)) == (10001, 0o400), p
        assert p.read_text() == (tmp_path / "credentials" / p.name).read_text()  # the same password


# ---- camera-entrypoint.sh: the sim profile's camera addresses ----------------------------------------------
def fake_service(tmp_path: Path) -> dict[str, str]:
    """A stand-in fgc-camera-service on PATH that prints the config it is given."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    exe = bin_dir / "fgc-camera-service"
    exe.write_text('#!/bin/sh\ncat "$FGC_CONFIG"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return {"PATH": f"{bin_dir}:{os.environ['PATH']}"}


SIM_CAMERAS = """[[camera_service.cameras]]
label = "cam0"
device_id = "127.0.0.1"
[[camera_service.cameras]]
label = "cam1"
device_id   =   "127.0.0.12"
"""


def test_sim_camera_net_moves_loopback_device_ids(tmp_path, monkeypatch):
    config = tmp_path / "fgc.toml"
    config.write_text(SIM_CAMERAS)
    moved = tmp_path / "moved.toml"
    # the script writes its copy under /run/fgc in the image; here the same code path with a writable dir
    script = (DOCKER / "camera-entrypoint.sh").read_text().replace("/run/fgc/camera-service.toml", str(moved))
    (tmp_path / "entry.sh").write_text(script)
    env = {**os.environ, **fake_service(tmp_path), "FGC_CONFIG": str(config), "FGC_SIM_CAMERA_NET": "127.0.7"}
    done = subprocess.run(["bash", str(tmp_path / "entry.sh")], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert 'device_id = "127.0.7.1"' in done.stdout and '"127.0.7.12"' in done.stdout
    assert "127.0.0." not in done.stdout
    assert "2 device_id(s) moved" in done.stderr


def test_rig_config_is_used_as_it_is(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text('[[camera_service.cameras]]\nlabel = "cam0"\ndevice_id = "192.168.10.11"\n')
    env = {**fake_service(tmp_path), "FGC_CONFIG": str(config), "FGC_SIM_CAMERA_NET": ""}
    done = run("camera-entrypoint.sh", env=env)
    assert done.returncode == 0 and done.stdout == config.read_text()


def test_a_non_loopback_camera_net_is_refused(tmp_path):
    env = {**fake_service(tmp_path), "FGC_CONFIG": str(tmp_path / "x.toml"), "FGC_SIM_CAMERA_NET": "10.0.0"}
    done = run("camera-entrypoint.sh", env=env)
    assert done.returncode == 2 and "127.X.Y" in done.stderr
    done = run("loopback-addresses.sh", "192.168.1", "4")
    assert done.returncode == 2 and "loopback only" in done.stderr


# ---- health checks -------------------------------------------------------------------------------------
def test_heartbeat_fresh_follows_the_file_age(tmp_path):
    beat = tmp_path / "heartbeat"
    env = {"FGC_HEARTBEAT_FILE": str(beat)}
    missing = run("heartbeat-fresh.sh", "15", env=env)
    assert missing.returncode == 1 and "does not exist" in missing.stderr
    beat.touch()
    assert run("heartbeat-fresh.sh", "15", env=env).returncode == 0
    old = time.time() - 40
    os.utime(beat, (old, old))
    stale = run("heartbeat-fresh.sh", "15", env=env)
    assert stale.returncode == 1 and "40 s old" in stale.stderr


def test_listening_check_sees_a_listener_of_this_process_tree():
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        port = srv.getsockname()[1]
        check = [sys.executable, str(DOCKER / "listening.py"), str(port)]
        # bound but not listening: not up yet
        assert subprocess.run(check, capture_output=True).returncode == 1
        srv.listen(1)
        up = subprocess.run(check, capture_output=True, text=True)
        assert up.returncode == 0, up.stderr
    gone = subprocess.run(check, capture_output=True, text=True)
    assert gone.returncode == 1 and "nothing listens" in gone.stderr


def test_gvcp_ping_against_a_real_fake_camera(fake_cameras):
    (cam,) = fake_cameras(1, first=71)
    up = run("gvcp-ping.sh", cam.host)
    assert up.returncode == 0, up.stderr
    nobody = run("gvcp-ping.sh", camera_address(72))
    assert nobody.returncode == 1 and "no GVCP discovery answer" in nobody.stderr


def test_loopback_addresses_are_put_on_lo():
    if os.geteuid() != 0:
        pytest.skip("adding loopback addresses needs root (CAP_NET_ADMIN)")
    net = camera_address(0).rsplit(".", 1)[0]  # 127.0.<FGC_TEST_NET>, as make test-compose uses
    done = run("loopback-addresses.sh", net, "2")
    assert done.returncode == 0, done.stderr
    shown = subprocess.run(["ip", "-4", "addr", "show", "dev", "lo"], capture_output=True, text=True).stdout
    assert f"inet {net}.1/" in shown and f"inet {net}.2/" in shown
    again = run("loopback-addresses.sh", net, "2")  # idempotent: present addresses are fine
    assert again.returncode == 0, again.stderr
