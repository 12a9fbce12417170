"""Benchmark, target 5: the memory of every service at steady state and after N captures of a fast
zero-move run, sampled along the way (is it flat?), and the CPU each one used meanwhile.

Real processes: Mosquitto, motor-sim (100 Hz telemetry), motor-gateway, scheduler (one waypoint: every
move has zero length; settle_ms 0, interval 0.01 s), four fake cameras at 256x256 (Mono8, Mono8, Mono16,
RGB8), the camera-service, one encoder-worker (lossless effort 1) and the recorder. The run lasts
--seconds (75 s at scale 1, about 1,000 captures on a quiet 2-core machine): 10,000 captures would take
some ten minutes here, more than all of `make bench` may. Flat = the growth from the steady-state sample
(after a warm-up) to the end, per 1,000 captures, from a least-squares line through the samples.

usage: .venv/bin/python benchmarks/memory_bench.py [--seconds 75] [--warmup-s 10]
"""

from __future__ import annotations

import time

import numpy as np
from _report import Report, suite_args
from _rig import (
    CAMERA_BINARY,
    BenchClient,
    Broker,
    CpuMeter,
    Stack,
    camera_tables,
    memory_mib,
    remove,
    rig_config,
    service_pids,
    skip_reason,
    start_fake_cameras,
    wait_online,
    workdir,
)

PYTHON_SERVICES = ["motor_sim", "motor_gateway", "scheduler", "encoder_worker", "recorder"]
LIMIT_MIB = 80.0
FLAT_MIB_PER_1000 = 1.0  # growth per 1,000 captures that still counts as flat
FORMATS = ["Mono8", "Mono8", "Mono16", "RGB8"]


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=75.0)
    ap.add_argument("--warmup-s", type=float, default=10.0)
    args = ap.parse_args()
    rep = Report("memory")
    cameras_ok = skip_reason() is None and CAMERA_BINARY.exists()
    work, shm = workdir("memory"), workdir("memory-spool", shm=True)
    broker = Broker(work / "mosquitto").start()
    cams = start_fake_cameras(4, first=41, serial_prefix="FGC-MEM-", logdir=work / "logs") if cameras_ok else None
    spool = shm / "spool"
    tables = {
        "motor_sim": {"telemetry_hz": 100, "yaw": {"standstill_ms": 0}, "pitch": {"standstill_ms": 0}},
        "scheduler": {
            "interval_s": 0.01,
            "settle_ms": 0,
            "restore_state": False,
            "restore_wait_s": 0.0,
            "grid": {"yaw_deg": [0.0], "pitch_deg": [0.0]},
        },
        "encoder_worker": {"spool_dir": str(spool), "effort": 1, "lossless": True},
    }
    if cams is not None:
        tables["camera_service"] = {
            "spool_dir": str(spool),
            "cameras": camera_tables([c.host for c in cams], FORMATS, 256, 256, packet_size=1400),
        }
    config = rig_config(work, broker, **tables)
    stack = Stack(config, work / "logs")
    bus = BenchClient(broker, ("fgc/rig1/camera/cmd/trigger", "fgc/rig1/+/status"), "bench-mem")
    names = PYTHON_SERVICES + (["camera_service"] if cams is not None else [])
    samples: list[tuple[float, int, dict]] = []
    try:
        for name in names:
            stack.start(name)
        wait_online(bus, [n for n in names if n != "motor_sim"], 60)
        pids = service_pids(stack, broker)
        trig = lambda: len(bus.by_type.get("fgc.camera.trigger.v1", []))  # noqa: E731
        time.sleep(args.warmup_s * min(1.0, args.scale * 2))
        cpu = CpuMeter(pids)
        t0, n0 = time.monotonic(), trig()
        duration = args.seconds * args.scale
        while True:
            now = time.monotonic()
            samples.append((now - t0, trig() - n0, {n: memory_mib(p) for n, p in pids.items()}))
            if now - t0 >= duration:
                break
            time.sleep(min(5.0, max(0.5, duration / 15)))
        cpu_pct = cpu.percent()
        captures = trig() - n0
        alive = {n: stack.alive(n) for n in names}
    finally:
        bus.close()
        stack.stop_all()
        if cams is not None:
            cams.stop_all()
        broker.stop()
        remove(work)
        remove(shm)
    elapsed = samples[-1][0]
    print(
        f"memory: {captures} captures in {elapsed:.0f} s ({captures / elapsed * 60:.0f}/min) after a "
        f"{args.warmup_s:.0f} s warm-up; {'4 fake cameras 256x256' if cams is not None else 'no cameras'}"
    )
    growth = {}
    for name in names + ["mosquitto"]:
        xs = np.array([s[1] for s in samples], float)
        ys = np.array([s[2][name]["rss"] for s in samples], float)
        slope = float(np.polyfit(xs, ys, 1)[0]) * 1000 if len(xs) > 2 and np.ptp(xs) > 0 else float("nan")
        first, last = samples[0][2][name], samples[-1][2][name]
        growth[name] = round(slope, 2)
        print(
            f"  {name:15} RSS {first['rss']:6.1f} MiB steady -> {last['rss']:6.1f} MiB after {captures} captures "
            f"(peak {last['peak']:.1f}; {slope:+.2f} MiB per 1,000 captures); CPU {cpu_pct.get(name, 0):.0f} % of a "
            f"core{'' if alive.get(name, True) else '  (DIED)'}"
        )
        python = name in PYTHON_SERVICES
        flat = slope == slope and slope <= FLAT_MIB_PER_1000
        rep.add(
            f"memory.{name}.rss_end",
            f"RSS {name} after {captures} captures",
            last["rss"],
            "MiB",
            5,
            f"{LIMIT_MIB:.0f} MiB" if python else f"steady {first['rss']:.0f} MiB",
            last["rss"] / LIMIT_MIB if python else last["rss"] / first["rss"],
            f"<= {LIMIT_MIB:.0f} MiB and flat" if python else "",
            (last["rss"] <= LIMIT_MIB and flat) if python else None,
            f"steady {first['rss']:.0f} MiB, {slope:+.2f} MiB/1000 captures",
        )
    rep.add(
        "memory.captures",
        "  captures in the memory run",
        float(captures),
        "",
        5,
        "10,000 asked",
        captures / 10_000,
        note=f"{elapsed:.0f} s, {captures / elapsed * 60:.0f}/min",
    )
    rep.detail(
        "samples",
        [{"t_s": round(t, 1), "captures": n, "rss": {k: v["rss"] for k, v in m.items()}} for t, n, m in samples],
    )
    rep.detail("growth_mib_per_1000", growth)
    rep.detail("cpu_percent", cpu_pct)
    rep.write(args.json)


if __name__ == "__main__":
    main()
