"""The scripts the images run (deploy/docker/), exercised on the host with real processes, files and sockets:
the encoder replicas' instance slots (real flock), the camera-service's sim address move, the health checks
(heartbeat age, a listening socket of this process tree, GVCP discovery against a real fake camera).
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

from tests.fixtures.fake_cameras import camera_address, fake_cameras  # noqa: F401  (registers the fixture)

DOCKER = Path(__file__).resolve().parents[2] / "deploy" / "docker"


def run(script: str, *args: str, env: dict[str, str] | None = None, timeout: float = 20) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["bash", str(DOCKER / script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


# ---- entrypoint.sh: one instance id a replica ------------------------------------------------------------
def start_worker(slots: Path, marker: Path) -> subprocess.Popen:
    """The entrypoint running a stand-in service that reports its instance id and keeps running."""
    cmd = f'echo "$FGC_ENCODER_WORKER__INSTANCE" > {marker}; exec sleep 60'
    env = {**os.environ, "FGC_INSTANCE_SLOTS": str(slots)}
    env.pop("FGC_ENCODER_WORKER__INSTANCE", None)
    return subprocess.Popen(["bash", str(DOCKER / "entrypoint.sh"), "bash", "-c", cmd], env=env)


def instance_of(marker: Path) -> str:
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        if marker.is_file() and marker.read_text().strip():
            return marker.read_text().strip()
        time.sleep(0.05)
    raise AssertionError(f"{marker} never written")


def test_replicas_get_distinct_slots_and_a_restart_gets_its_own_back(tmp_path):
    slots = tmp_path / "slots"
    a = start_worker(slots, tmp_path / "a")
    b = start_worker(slots, tmp_path / "b")
    procs = [a, b]
    try:
        ids = {instance_of(tmp_path / "a"), instance_of(tmp_path / "b")}
        assert ids == {"w1", "w2"}
        died = instance_of(tmp_path / "a")
        a.kill()  # a crash: the kernel drops the lock with the process
        a.wait()
        c = start_worker(slots, tmp_path / "c")
        procs.append(c)
        assert instance_of(tmp_path / "c") == died
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_an_explicit_instance_is_kept_and_no_slot_is_taken(tmp_path):
    env = {"FGC_INSTANCE_SLOTS": str(tmp_path / "slots"), "FGC_ENCODER_WORKER__INSTANCE": "fixed"}
    done = run("entrypoint.sh", "bash", "-c", 'echo "$FGC_ENCODER_WORKER__INSTANCE"', env=env)
    assert done.returncode == 0 and done.stdout.strip() == "fixed"
    assert not (tmp_path / "slots").exists()


def test_every_slot_taken_is_a_clear_error(tmp_path):
    slots = tmp_path / "slots"
    holder = start_worker(slots, tmp_path / "a")
    try:
        instance_of(tmp_path / "a")
        env = {"FGC_INSTANCE_SLOTS": str(slots), "FGC_INSTANCE_SLOTS_MAX": "1"}
        done = run("entrypoint.sh", "true", env=env)
        assert done.returncode == 2 and "every instance slot" in done.stderr
    finally:
        holder.kill()
        holder.wait()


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
