"""`make faults`: each scenario on the full simulated rig, one row of the table each; every row must show
0 lost and 0 doubled. `make test` runs them small (2 cameras, short outages), `make faults` full size."""

from __future__ import annotations

import os
import subprocess
import time

import pytest

from fgc_common.clock import unix_ms
from tests.harness.wait import wait_stable

from .conftest import ROWS
from .netproxy import NetProxy
from .rig import SIZE, FaultRig, Row

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600 if SIZE.cameras > 2 else 300)]


def record(row: Row) -> None:
    ROWS.append(row)
    assert row.lost == 0 and row.doubled == 0, "\n".join(row.details[:30])
    assert row.triggered > 0 and row.catalog > 0


@pytest.fixture
def rig(cameras, tmp_path):
    made: list[FaultRig] = []

    def make(**kw) -> FaultRig:
        r = FaultRig(tmp_path / f"rig{len(made)}", list(cameras), **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.stop()


def recover(r: FaultRig, since_ms: int) -> float:
    """Seconds from since_ms (the fault's end) to the first whole capture triggered after it."""
    r.wait_captures(1, since_ms=since_ms, timeout=120)
    return (unix_ms() - since_ms) / 1000.0


def test_1_broker_sigkill_and_restart(rig):
    r = rig().start()
    r.wait_captures(SIZE.warmup)
    r.broker.kill()
    time.sleep(1.0)  # the fault under test: the broker stays dead for a second
    r.broker.start()  # same port, same persistence directory
    back = unix_ms()
    rec = recover(r, back)
    r.wait_captures(SIZE.after, since_ms=back)
    r.drain()
    record(r.tally("1 broker SIGKILL, restart", rec, "persistence on, autosave 1 s"))


def test_2_each_service_sigkill_and_restart(rig):
    r = rig().start()
    r.wait_captures(SIZE.warmup)
    worst, notes = 0.0, []
    for name in ("camera_service", "encoder_worker", "recorder", "scheduler", "motor_gateway"):
        r.stack.kill(name)
        time.sleep(SIZE.outage_s / 2)  # the fault under test: the service stays dead
        r.stack.start(name)
        back = unix_ms()
        took = recover(r, back)
        worst = max(worst, took)
        notes.append(f"{name} {took:.0f}s")
    r.wait_captures(SIZE.after, since_ms=back)
    r.drain()
    record(r.tally("2 each service SIGKILL, restart", worst, "worst of: " + ", ".join(notes)))


def test_3_recorder_down_past_the_broker_queue(rig):
    r = rig(broker_conf="max_queued_messages 40").start()
    r.wait_captures(SIZE.warmup)
    r.stack.kill("recorder")
    before = len(list(r.data.glob("*/*.json")))
    # far more than 40 events happen meanwhile: the broker drops the rest for it
    wait_stable(lambda: len(list(r.data.glob("*/*.json"))), before + 8 * len(r.labels), quiet_s=120, timeout=120)
    r.stack.start("recorder")
    back = unix_ms()
    rec = recover(r, back)
    r.drain()
    row = r.tally("3 recorder down, its queue overflows", rec)
    dropped = row.published - row.stored
    row.note = f"broker dropped {dropped} queued events (max_queued_messages 40); every CamEvent from its sidecar"
    assert dropped > 0, "the scenario did not overflow the recorder's queue"
    assert "dropped" in (r.workdir / "mosquitto" / "mosquitto.log").read_text(errors="replace").lower()
    record(row)


def _held(r: FaultRig, since: float) -> bool:
    return any(
        m.at >= since and m.data["phase"] == "held" and any("motor link" in h for h in m.data["hold"] or [])
        for m in r.probe.of_type("fgc.scheduler.state.v1")
    )


def test_4a_serial_link_cut_pty_closed(rig):
    r = rig().start()
    r.wait_captures(SIZE.warmup)
    cut = time.monotonic()
    r.stack.kill("motor_sim")  # the pty closes under the gateway
    r.probe.wait_for(lambda _: _held(r, cut), timeout=20, what="scheduler held: motor link down")
    time.sleep(SIZE.outage_s)  # the fault under test: the link stays cut
    r.stack.start("motor_sim")
    back = unix_ms()
    rec = recover(r, back)
    r.drain()
    record(r.tally("4a serial link cut (pty closed)", rec, "scheduler held (motor link down), resumed by itself"))


def test_4b_serial_link_cut_tcp_dropped(rig):
    from tests.harness.broker import free_port

    sim_port = free_port()
    proxy = NetProxy(("127.0.0.1", sim_port), delay_s=0.0, loss=0.0)
    r = rig(motor_sim={"tcp_port": sim_port}, motor_gateway={"port": f"socket://127.0.0.1:{proxy.port}"})
    try:
        r.start()
        r.wait_captures(SIZE.warmup)
        cut = time.monotonic()
        proxy.refuse = True
        proxy.cut()
        r.probe.wait_for(lambda _: _held(r, cut), timeout=20, what="scheduler held: motor link down")
        time.sleep(SIZE.outage_s)  # the fault under test: the link stays cut
        proxy.refuse = False
        back = unix_ms()
        rec = recover(r, back)
        r.drain()
        record(r.tally("4b serial link cut (TCP dropped)", rec, "scheduler held, resumed by itself"))
    finally:
        proxy.close()


def test_5_one_camera_gone_and_back(rig, cameras):
    r = rig().start()
    r.wait_captures(SIZE.warmup)
    gone = unix_ms()
    cameras[1].kill()
    time.sleep(SIZE.camera_gone_s)  # the fault under test: the camera stays away
    during = r.complete_in_catalog(gone)
    cameras[1].start()
    back = unix_ms()
    rec = recover(r, back)
    r.drain()
    row = r.tally(f"5 cam1 gone {SIZE.camera_gone_s:.0f} s, back", rec)
    # the others never stopped: cam0 stored images of captures triggered while cam1 was away
    conn = r.db()
    cam0 = conn.execute(
        "SELECT count(*) FROM events e JOIN events t ON t.capture_id = e.capture_id "
        "WHERE e.type = 'fgc.image.stored.v1' AND json_extract(CAST(e.payload AS TEXT), '$.data.label') = 'cam0' "
        "AND t.type = 'fgc.camera.trigger.v1' AND t.time_ms BETWEEN ? AND ?",
        (gone, back),
    ).fetchone()[0]
    conn.close()
    row.note = f"cam0 stored {cam0} images while cam1 was away"
    assert cam0 >= 2, f"cam0 stopped while cam1 was away ({len(during)} whole captures then)"
    record(row)


@pytest.fixture
def small_disk(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("a small tmpfs for the output disk needs root (mount)")
    mounts: list[str] = []

    def make(path, size: str) -> str:
        path.mkdir(parents=True, exist_ok=True)
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], check=True)
        mounts.append(str(path))
        return str(path)

    yield make
    for m in mounts:
        subprocess.run(["umount", "-l", m])


def fill(path, leave: int = 0) -> None:
    st = os.statvfs(path)
    free = st.f_bavail * st.f_frsize
    with open(os.path.join(path, ".filler"), "wb") as f:
        try:
            f.write(b"\0" * max(0, free - leave))
        except OSError:
            pass


def test_6a_output_disk_full_without_retention(rig, small_disk):
    r = rig()
    small_disk(r.data, "16m")
    r.start()
    r.wait_captures(SIZE.warmup)
    fill(r.data)  # the disk is full
    r.probe.wait_for(
        lambda _: any(m.data["code"] == "encoder.write_failed" for m in r.probe.of_type("fgc.error.v1")),
        timeout=30,
        what="encoder.write_failed",
    )
    time.sleep(SIZE.outage_s)  # the outage under test: captures go on, the frames wait in the spool
    waiting = len(list((r.run / "spool").glob("*.frame")))
    os.unlink(r.data / ".filler")  # space returns
    back = unix_ms()
    rec = recover(r, back)
    r.drain()
    record(r.tally("6a output disk full, no retention", rec, f"{waiting} frames waited in the spool, then stored"))
    assert waiting > 0


def test_6b_output_disk_full_with_retention(rig, small_disk):
    r = rig(recorder={"retention": {"min_free_bytes": 6 * 1024 * 1024, "check_s": 0.5}})
    small_disk(r.data, "16m")
    r.start()
    r.wait_captures(SIZE.warmup)
    fill(r.data, leave=5 * 1024 * 1024)  # below the floor: retention deletes the oldest images
    r.probe.wait_type("fgc.retention.deleted.v1", timeout=60)
    back = unix_ms()
    rec = recover(r, back)
    r.wait_captures(SIZE.after, since_ms=back)
    r.drain()
    deleted = len(r.probe.of_type("fgc.retention.deleted.v1"))
    record(r.tally("6b output disk full, retention on", rec, f"retention deleted {deleted} images, capture went on"))


def test_7_slow_lossy_link_between_the_encoder_and_recorder_and_the_broker(rig):
    from tests.harness.broker import free_port

    port = free_port()
    proxy = NetProxy(("127.0.0.1", port), delay_s=0.2, loss=0.05)
    r = rig(proxied=({"encoder_worker", "recorder"}, proxy.port))
    r.broker.port = port
    try:
        r.start()
        r.wait_captures(SIZE.warmup + SIZE.after, timeout=240)
        r.drain()
        note = f"200 ms each way, {proxy.retransmitted} of {proxy.chunks} chunks held a retransmission (5 %)"
        record(r.tally("7 200 ms + 5 % loss: encoder, recorder", None, note))
    finally:
        proxy.close()
