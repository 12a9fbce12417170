"""The camera-service tells its supervisor the truth: exit 0 on SIGTERM/SIGINT even with its cameras
killed (teardown bounded), READY=1 / WATCHDOG=1 / STOPPING=1 on $NOTIFY_SOCKET, a heartbeat file whose
mtime keeps moving. The bounds are generous: these are hang checks, not timing assertions."""

from __future__ import annotations

import signal
import socket
import time
from pathlib import Path

import pytest

from tests.harness.fake_cameras import camera_address
from tests.harness.wait import wait_until

from .conftest import BINARY, camera_entry

pytestmark = pytest.mark.integration


def wait_exit(proc, timeout: float) -> tuple[int, float]:
    t0 = time.monotonic()
    rc = proc.wait(timeout)
    return rc, time.monotonic() - t0


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stop_with_the_cameras_killed_exits_0_in_bounded_time(camera_rig, sig):
    rig = camera_rig(["Mono8", "Mono8"], width=64, height=48, frame_timeout_ms=20000)
    rig.trigger("before")
    rig.wait_frames("before", 2)
    for cam in rig.cams:
        cam.kill()  # gone without a goodbye: every Aravis call to them now waits for GVCP timeouts
    rig.trigger("into-the-void")  # workers now wait for frames (20 s timeout) from dead cameras
    time.sleep(0.5)  # under test: a stop half a second into the workers' wait on dead cameras (no event says they wait)
    proc = rig.stack.procs["camera_service"]
    proc.send_signal(sig)
    rc, took = wait_exit(proc, timeout=60)
    assert rc == 0, rig.stack.log("camera_service")[-3000:]
    assert took < 30, f"stop took {took:.1f} s"
    assert "stopped" in rig.stack.log("camera_service")
    print(f"\n{sig.name} with both cameras killed: exit 0 after {took:.1f} s")


@pytest.mark.timeout(60)
def test_ready_watchdog_stopping_and_heartbeat(rig_config, stack, tmp_path):
    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built")
    notify = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify))
    sock.settimeout(1.0)
    heartbeat = tmp_path / "heartbeat"
    # no camera answers here: liveness is about the broker connection and the loops, not the cameras
    config = rig_config(camera_service={"cameras": [camera_entry("cam0", camera_address(251), "Mono8", 64, 48)]})
    s = stack(config)
    s.env.update({"NOTIFY_SOCKET": str(notify), "FGC_HEARTBEAT_FILE": str(heartbeat)})
    proc = s.start("camera_service", command=[str(BINARY), "--config", str(config)])
    seen: list[str] = []

    def receive(state: str) -> bool:
        try:
            seen.extend(sock.recv(4096).decode().split("\n"))
        except TimeoutError:
            pass
        return state in seen

    def receive_until(state: str, timeout: float) -> None:
        try:
            wait_until(lambda: receive(state), timeout, state, interval=0)
        except AssertionError:
            raise AssertionError(
                f"no {state} on NOTIFY_SOCKET within {timeout} s; got {seen}\n{s.log('camera_service')}"
            ) from None

    try:
        receive_until("READY=1", 20)
        assert heartbeat.exists()
        first = heartbeat.stat().st_mtime_ns
        receive_until("WATCHDOG=1", 10)
        wait_until(lambda: heartbeat.stat().st_mtime_ns > first, 10, "the heartbeat file refreshed", interval=0.2)
        assert seen.index("READY=1") < seen.index("WATCHDOG=1")
        proc.send_signal(signal.SIGTERM)
        receive_until("STOPPING=1", 10)
        rc, _ = wait_exit(proc, timeout=30)
        assert rc == 0
    finally:
        sock.close()


@pytest.mark.timeout(30)
def test_spool_path_that_is_a_file_is_a_config_error(rig_config, tmp_path):
    import subprocess

    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built")
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    config = rig_config(
        camera_service={
            "spool_dir": str(blocker),
            "cameras": [camera_entry("cam0", camera_address(251), "Mono8", 64, 48)],
        }
    )
    r = subprocess.run([str(BINARY), "--config", str(config)], capture_output=True, timeout=20)
    assert r.returncode == 2, r.stderr
    assert b"spool" in r.stderr and str(blocker).encode() in r.stderr
    assert not Path(blocker).is_dir()
