"""Benchmark (figures only, asserts nothing about time): trigger -> CamEvent latency with four cameras.

A real Mosquitto, four Aravis fake cameras on 127.0.0.31..34, the C++ camera-service and one
encoder-worker (lossless, effort 3, as config/sim.toml) run as real processes. Triggers are sent one
at a time, as the scheduler does; for each camera the time from publishing fgc.camera.trigger.v1 to
receiving its fgc.image.stored.v1 is taken, and p50/p99 printed per camera and over all.

usage: .venv/bin/python benchmarks/pipeline_bench.py [--triggers 40] [--width 640] [--height 480]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from _stats import percentile  # noqa: E402

from tests.conftest import SIM_CONFIG, _deep_merge, dump_toml  # noqa: E402
from tests.fixtures.broker import Broker  # noqa: E402
from tests.fixtures.bus_probe import Probe  # noqa: E402
from tests.fixtures.fake_cameras import skip_reason, start_fake_cameras  # noqa: E402
from tests.fixtures.stack import COMMANDS, Stack  # noqa: E402

FORMATS = ("Mono8", "Mono8", "Mono16", "RGB8")  # as config/sim.toml


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--triggers", type=int, default=40)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args()
    binary = Path(COMMANDS["camera_service"][0])
    reason = skip_reason() or (None if binary.exists() else f"{binary} not built")
    if reason:
        print(f"pipeline benchmark skipped: {reason}")
        return 0
    work = Path(tempfile.mkdtemp(prefix="fgc-bench-pipeline-"))
    broker = Broker(work / "mosquitto").start()
    cams = start_fake_cameras(4, first=31, serial_prefix="FGC-PIPE-", logdir=work / "logs")
    cfg = tomllib.loads(SIM_CONFIG.read_text())
    cameras = [
        {
            "label": f"cam{i}",
            "device_id": c.host,
            "pixel_format": fmt,
            "width": args.width,
            "height": args.height,
            "offset_x": 0,
            "offset_y": 0,
            "exposure_us": 2000.0,
            "gain_db": 0.0,
            "packet_size": 1400,
            "inter_packet_delay": 0,
            "frame_timeout_ms": 3000,
        }
        for i, (c, fmt) in enumerate(zip(cams, FORMATS))
    ]
    cfg = _deep_merge(
        cfg,
        {
            "broker": broker.client_config(),  # each service logs in with the test credentials
            "logging": {"level": "WARNING"},
            "camera_service": {
                "spool_dir": str(work / "spool"),
                "schema_dir": str(REPO / "schemas"),
                "cameras": cameras,
            },
            "encoder_worker": {"spool_dir": str(work / "spool"), "output_dir": str(work / "data"), "instance": "bench"},
        },
    )
    config = work / "bench.toml"
    config.write_text(dump_toml(cfg))
    stack = Stack(config, work / "logs")
    probe = None
    try:
        probe = Probe(broker.host, broker.port, client_id="fgc-bench-pipeline")
        stack.start("encoder_worker")
        stack.start("camera_service")
        probe.wait_for(
            lambda msgs: (
                {m.data["label"] for m in msgs if m.type == "fgc.camera.status.v1" and m.data["online"]}
                >= {c["label"] for c in cameras}
            ),
            30,
            "4 cameras online",
        )
        probe.wait_type("fgc.service.status.v1", where=lambda m: "encoder_worker" in m.topic, timeout=30)
        latency: dict[str, list[float]] = {c["label"]: [] for c in cameras}
        failed = 0
        for i in range(args.triggers):
            cid = f"bench-{i}"
            sent = time.monotonic()
            probe.send(
                "fgc/rig1/camera/cmd/trigger",
                "fgc.camera.trigger.v1",
                {"capture_id": cid, "unix_ms": int(time.time() * 1000) + i, "yaw_deg": 0.0, "pitch_deg": 0.0},
            )
            try:
                got = probe.wait_type(
                    "fgc.image.stored.v1", count=4, timeout=20, where=lambda m: m.data["capture_id"] == cid
                )
            except AssertionError:
                failed += 1
                continue
            for m in got:
                latency[m.data["label"]].append((m.at - sent) * 1000)
        everything = [v for vs in latency.values() for v in vs]
        print(
            f"pipeline: trigger -> CamEvent, {args.triggers} triggers, 4 cameras {args.width}x{args.height} "
            f"({', '.join(FORMATS)}), lossless effort {cfg['encoder_worker']['effort']}, one encoder-worker"
        )
        for label, vs in latency.items():
            print(
                f"  {label} ({cameras[int(label[3:])]['pixel_format']}): p50 {percentile(vs, 50):.0f} ms  "
                f"p99 {percentile(vs, 99):.0f} ms  (n={len(vs)})"
            )
        print(
            f"  all cameras: p50 {percentile(everything, 50):.0f} ms  p99 {percentile(everything, 99):.0f} ms; "
            f"captures incomplete after 20 s: {failed}"
        )
    finally:
        if probe is not None:
            probe.close()
        stack.stop_all()
        cams.stop_all()
        broker.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
