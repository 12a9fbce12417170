"""Benchmark of the camera-service (figures only, asserts nothing about time): trigger -> frame-event
latency per camera (p50/p99), frames per second with four cameras, and the service's memory.

Four Aravis fake cameras on 127.0.0.21..24 (root needed for the extra loopback addresses) at the fake
camera's largest frame, 2048 x 2048 Mono8 (its sensor is 2048 x 2048, so the rig's 2448 x 2048 cannot be
simulated), a real Mosquitto on a free port, the built binary, spool on tmpfs (/dev/shm), each spool
file deleted as soon as its event arrives (standing in for the encoder-worker).

usage: .venv/bin/python benchmarks/camera_service.py [--triggers 100] [--seconds 10] [--width 2048] [--height 2048]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "services"))

import paho.mqtt.client as mqtt  # noqa: E402
from _stats import percentile  # noqa: E402

from tests.fixtures.broker import Broker  # noqa: E402
from tests.fixtures.fake_cameras import skip_reason, start_fake_cameras  # noqa: E402

BINARY = REPO / "build" / "camera_service" / "fgc-camera-service"
RIG = "rig1"


def rss_kib(pid: int) -> tuple[int, int]:
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        fields[key] = value.strip()
    return int(fields["VmRSS"].split()[0]), int(fields["VmHWM"].split()[0])


class Bus:
    """Sends triggers, records frame/error events with their arrival time, deletes spool files."""

    def __init__(self, host: str, port: int, login: tuple[str, str]):
        self.cond = threading.Condition()
        self.frames: dict[str, dict[str, float]] = {}
        self.errors: list[dict] = []
        self.online: set[str] = set()
        self.seq = 0
        self.c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="fgc-bench-camera", protocol=mqtt.MQTTv5)
        self.c.username_pw_set(*login)
        self.c.on_message = self.on_message
        ready = threading.Event()
        self.c.on_connect = lambda c, u, f, rc, p: c.subscribe(f"fgc/{RIG}/#", qos=1)
        self.c.on_subscribe = lambda *a: ready.set()
        self.c.connect(host, port)
        self.c.loop_start()
        ready.wait(10)

    def on_message(self, client, userdata, msg) -> None:
        now = time.monotonic()
        try:
            env = json.loads(msg.payload)
        except ValueError:
            return
        t, d = env.get("type"), env.get("data", {})
        with self.cond:
            if t == "fgc.camera.frame.v1":
                self.frames.setdefault(d["capture_id"], {})[d["label"]] = now
                try:
                    os.unlink(d["spool_path"])
                except OSError:
                    pass
            elif t == "fgc.error.v1":
                self.errors.append(d)
            elif t == "fgc.camera.status.v1":
                (self.online.add if d["online"] else self.online.discard)(d["label"])
            self.cond.notify_all()

    def trigger(self, capture_id: str) -> float:
        self.seq += 1
        env = {
            "specversion": "1.0",
            "id": f"bench-{self.seq}",
            "source": f"fgc/{RIG}/bench",
            "type": "fgc.camera.trigger.v1",
            "time": time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime()),
            "datacontenttype": "application/json",
            "dataschema": "urn:fgc:schema:fgc.camera.trigger.v1",
            "sequence": self.seq,
            "data": {"capture_id": capture_id, "unix_ms": int(time.time() * 1000), "yaw_deg": 0.0, "pitch_deg": 0.0},
        }
        t = time.monotonic()
        self.c.publish(f"fgc/{RIG}/camera/cmd/trigger", json.dumps(env), qos=1)
        return t

    def wait(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(left)
        return True

    def done(self, capture_id: str, n: int) -> bool:
        got = len(self.frames.get(capture_id, {}))
        failed = sum(1 for e in self.errors if e.get("capture_id") == capture_id)
        return got + failed >= n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--triggers", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--width", type=int, default=2048)
    ap.add_argument("--height", type=int, default=2048)
    ap.add_argument("--format", default="Mono8")
    ap.add_argument("--packet-size", type=int, default=8192)
    args = ap.parse_args()

    reason = skip_reason() or (None if BINARY.exists() else f"{BINARY} not built")
    if reason:
        print(f"camera_service benchmark skipped: {reason}")
        return 0
    work = Path(tempfile.mkdtemp(prefix="fgc-bench-camera-", dir="/dev/shm" if Path("/dev/shm").is_dir() else None))
    broker = Broker(work / "mosquitto")
    broker.conf.parent.mkdir(parents=True, exist_ok=True)
    broker.start()
    cams = start_fake_cameras(4, first=21, serial_prefix="FGC-BENCH-")
    cameras = "".join(
        f"""
[[camera_service.cameras]]
label = "cam{i}"
device_id = "{c.host}"
pixel_format = "{args.format}"
width = {args.width}
height = {args.height}
exposure_us = 10000.0
packet_size = {args.packet_size}
inter_packet_delay = 0
frame_timeout_ms = 3000
"""
        for i, c in enumerate(cams)
    )
    config = work / "bench.toml"
    config.write_text(f"""[rig]
name = "{RIG}"
[broker]
host = "{broker.host}"
port = {broker.port}
credentials_dir = "{broker.credentials_dir}"
keepalive_s = 30
[logging]
level = "WARNING"
format = "text"
[camera_service]
spool_dir = "{work / "spool"}"
schema_dir = "{REPO / "schemas"}"
{cameras}""")
    log = open(work / "camera_service.log", "wb")
    proc = subprocess.Popen([str(BINARY), "--config", str(config)], stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
    try:
        bus = Bus(broker.host, broker.port, broker.login("fgc-bench-camera"))
        if not bus.wait(lambda: len(bus.online) == 4, 30):
            print(f"cameras not online: {sorted(bus.online)}; see {work / 'camera_service.log'}")
            return 1
        labels = [f"cam{i}" for i in range(4)]
        rss_idle = rss_kib(proc.pid)[0]

        # 1. latency: one trigger at a time, like the scheduler
        sent: dict[str, float] = {}
        for i in range(args.triggers):
            cid = f"lat-{i}"
            sent[cid] = bus.trigger(cid)
            bus.wait(lambda: bus.done(cid, 4), 10)
        per_cam = {lb: [bus.frames[c][lb] - t for c, t in sent.items() if lb in bus.frames.get(c, {})] for lb in labels}
        lat_errors = len([e for e in bus.errors if e.get("capture_id", "").startswith("lat-")])

        # 2. throughput: keep two captures in flight for `seconds`
        start = time.monotonic()
        n = 0
        inflight: list[str] = []
        while time.monotonic() - start < args.seconds:
            cid = f"tp-{n}"
            bus.trigger(cid)
            inflight.append(cid)
            n += 1
            if len(inflight) >= 2:
                first = inflight.pop(0)
                bus.wait(lambda: bus.done(first, 4), 10)
        for cid in inflight:
            bus.wait(lambda: bus.done(cid, 4), 10)
        elapsed = time.monotonic() - start
        tp_frames = sum(len(v) for k, v in bus.frames.items() if k.startswith("tp-"))
        tp_errors = len([e for e in bus.errors if e.get("capture_id", "").startswith("tp-")])
        rss, hwm = rss_kib(proc.pid)

        mb = args.width * args.height * {"Mono8": 1, "Mono16": 2, "RGB8": 3}.get(args.format, 1) / 1e6
        print(
            f"camera-service benchmark: 4 fake cameras, {args.width}x{args.height} {args.format} "
            f"({mb:.1f} MB a frame), GevSCPSPacketSize {args.packet_size}, spool on {work}"
        )
        print(
            f"  latency, trigger publish -> frame event received ({args.triggers} sequential triggers, "
            f"{lat_errors} failed frames):"
        )
        for lb in labels:
            v = per_cam[lb]
            print(
                f"    {lb}: n={len(v)} p50 {percentile(v, 50) * 1000:.1f} ms  p99 {percentile(v, 99) * 1000:.1f} ms"
                f"  max {max(v) * 1000 if v else float('nan'):.1f} ms"
            )
        print(
            f"  throughput, 2 captures in flight for {elapsed:.1f} s: {tp_frames} frames = "
            f"{tp_frames / elapsed:.1f} frames/s ({tp_frames / elapsed * mb:.0f} MB/s), {tp_errors} failed frames"
        )
        print(
            f"  service memory: RSS {rss_idle / 1024:.1f} MiB idle, {rss / 1024:.1f} MiB after, "
            f"peak {hwm / 1024:.1f} MiB"
        )
        codes: dict[str, int] = {}
        for e in bus.errors:
            codes[e["code"]] = codes.get(e["code"], 0) + 1
        if codes:
            print(f"  error events: {codes}")
        bus.c.loop_stop()
        bus.c.disconnect()
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        cams.stop_all()
        broker.stop()
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
