"""Benchmark, target 2: settle -> trigger. From the telemetry line that completes the settle window to the
trigger command arriving on camera/cmd/trigger (this client stands in for the camera-service), p50/p99
over >= 500 settles, beside the original design's 10 ms polling tick simulated on the same telemetry.

Real processes: Mosquitto, motor-sim (20 Hz telemetry, a fast axis, no overshoot, standstill flag at
once), motor-gateway, scheduler and recorder; no cameras, so a capture counts as taken at once and the
next short move (0.2 deg, back and forth) follows after interval_s = 0.01.

Which line completes the window is decided here from the lines alone: the first line after the move
that shows both axes still within tolerance opens it, the n-th line period after it closes it (n =
ceil(settle_ms / period), the line stamped within half a period of its end; scheduler/settle.py). Two
simulations run on the same stream of lines and arrival times: the original 10 ms tick (the same
scheduler, woken by the next tick after the completing line), and the strict `elapsed >= settle_ms` on
receive times this scheduler used before (which waits a line when the arrival jitter says 99.x ms).

Then the same loop while two libjxl encodes run without pause (as two encoder-workers would, effort 3,
two threads each, on 2048x2048 frames): once at the encoder-worker's configured niceness
([encoder_worker] nice) and once at nice 0, --load-settles each. The rig's two cores are shared with
encoding: this is the figure the control path has to hold there.

usage: .venv/bin/python benchmarks/settle_bench.py [--settles 500] [--settle-ms 50] [--telemetry-hz 20]
       [--load-settles 250]
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

from _profile import Sampler, print_summary, summarise
from _report import Report, scaled, suite_args
from _rig import (
    BenchClient,
    Broker,
    CpuMeter,
    Stack,
    memory_mib,
    remove,
    rig_config,
    service_pids,
    wait_online,
    workdir,
)
from _stats import fmt_summary, summary

from encoder_worker.config import EncoderWorkerSettings
from scheduler.settle import periods_needed

SERVICES = ["motor_sim", "motor_gateway", "scheduler", "recorder"]
TOL = 0.05
TICK_MS = 10.0
GOLDEN = (5**0.5 - 1) / 2  # an even spread of tick phases, settle after settle
ENCODER_NICE = EncoderWorkerSettings.model_fields["nice"].default
ENCODE_LOOP = """
import os, sys, numpy as np, imagecodecs
os.setpriority(os.PRIO_PROCESS, 0, int(sys.argv[1]))
img = (np.random.default_rng(1).integers(0, 48, (2048, 2048)) + np.arange(2048) // 16).astype(np.uint8)
while True:
    imagecodecs.jpegxl_encode(img, lossless=True, effort=3, numthreads=2)
"""


def encode_load(nice: int, count: int = 2) -> list[subprocess.Popen]:
    """count processes that encode without pause at this niceness (stand-ins for busy encoder-workers)."""
    return [subprocess.Popen([sys.executable, "-c", ENCODE_LOOP, str(nice)]) for _ in range(count)]


def stop_load(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.kill()
    for p in procs:
        p.wait(10)


def still_at(data: dict, yaw: float, pitch: float) -> bool:
    y, p = data["yaw"], data.get("pitch")
    ok = y["standstill"] and y["state"] == "idle" and abs(y["degrees"] - yaw) <= TOL
    return ok and (p is None or (p["standstill"] and p["state"] == "idle" and abs(p["degrees"] - pitch) <= TOL))


def analyse(msgs: list, settle_ms: float, period_ms: float, t0: float) -> dict:
    """Per settle: the completing line, the trigger's delay after it, and the two simulations."""
    n = periods_needed(settle_ms, period_ms)
    need = (n - 0.5) * period_ms
    out: dict[str, list[float]] = {"event": [], "from_stamp": [], "tick": [], "strict": [], "late_lines": []}
    early = unmatched = 0
    target = None
    window: list = []  # lines since the window opened
    for m in msgs:
        if m.type == "fgc.motor.cmd.v1" and m.data.get("action") == "move":
            target, window = (m.data["yaw_deg"], m.data["pitch_deg"]), []
        elif m.type == "fgc.motor.telemetry.v1" and target is not None:
            if still_at(m.data, *target):
                window.append(m)
            else:
                window = []
        elif m.type == "fgc.camera.trigger.v1" and target is not None:
            first = window[0] if window else None
            done = next(
                (w for w in window[1:] if w.data["received_unix_ms"] - first.data["received_unix_ms"] >= need), None
            )
            if first is not None and n == 0:
                done = first
            target, lines = None, window
            window = []
            if done is None:  # the trigger came before the line that completes the window
                early += first is not None
                unmatched += first is None
                continue
            delay = (m.at - done.at) * 1000.0
            out["event"].append(delay)
            out["from_stamp"].append(m.wall_ms - done.data["received_unix_ms"])
            # the tick's phase against the lines is arbitrary (and both are periodic): spread it evenly
            phase = (len(out["tick"]) * GOLDEN % 1.0) * TICK_MS
            since = (done.at - t0) * 1000.0
            out["tick"].append(delay + (phase - since) % TICK_MS)
            # the old rule: the first line whose arrival is settle_ms after the window's first arrival; the
            # run moves on after the trigger, so a line it would have waited for is one period later
            strict_at = next((w.at for w in lines[1:] if (w.at - first.at) * 1000.0 + 1e-6 >= settle_ms), None)
            if strict_at is None:
                periods = math.ceil((settle_ms - (done.at - first.at) * 1000.0) / period_ms - 1e-9)
                strict_at = done.at + max(1, periods) * period_ms / 1000.0
            out["strict"].append(delay + (strict_at - done.at) * 1000.0)
            out["late_lines"].append(round((strict_at - done.at) * 1000.0 / period_ms))
    return {**out, "early": early, "unmatched": unmatched}


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--settles", type=int, default=500)
    ap.add_argument("--settle-ms", type=int, default=50)
    ap.add_argument("--telemetry-hz", type=int, default=20)
    ap.add_argument("--load-settles", type=int, default=250, help="settles per encode-load phase")
    ap.add_argument("--profile", type=Path, help="py-spy the scheduler and the gateway into this directory")
    args = ap.parse_args()
    want = scaled(args.settles, args.scale, 20)
    load_want = scaled(args.load_settles, args.scale, 20)
    windows: dict[int, tuple[float, float]] = {}  # niceness of the encode load -> (start, end) monotonic
    period_ms = 1000.0 / args.telemetry_hz
    rep = Report("settle")
    work = workdir("settle")
    broker = Broker(work / "mosquitto").start()
    axis = {"max_speed_counts_s": 20000.0, "accel_counts_s2": 100000.0, "overshoot_counts": 0, "standstill_ms": 0}
    config = rig_config(
        work,
        broker,
        motor_sim={"telemetry_hz": args.telemetry_hz, "yaw": axis, "pitch": axis},
        scheduler={
            "interval_s": 0.01,
            "settle_ms": args.settle_ms,
            "settle_tolerance_deg": TOL,
            "restore_state": False,
            "restore_wait_s": 0.0,
            "grid": {"yaw_deg": [0.0, 0.2], "pitch_deg": [0.0]},
        },
    )
    stack = Stack(config, work / "logs")
    bus = BenchClient(broker, client_id="bench-settle")
    try:
        for name in SERVICES:
            stack.start(name)
        wait_online(bus, ["motor_gateway", "scheduler", "recorder"])
        bus.wait(lambda: len(bus.by_type.get("fgc.camera.trigger.v1", [])) >= 5, 60, "the first settles")
        pids = service_pids(stack, broker)
        rss0 = {n: memory_mib(p) for n, p in pids.items()}
        cpu = CpuMeter(pids)
        spies = {}
        if args.profile:
            spies = {
                n: Sampler(pids[n], args.profile / f"{n}-settle.txt").start() for n in ("scheduler", "motor_gateway")
            }
        t0 = time.monotonic()
        n0 = len(bus.of("fgc.camera.trigger.v1"))
        timeout = 30 + want * 0.6
        bus.wait(lambda: len(bus.by_type.get("fgc.camera.trigger.v1", [])) >= n0 + want + 1, timeout, f"{want} settles")
        elapsed = time.monotonic() - t0
        n1 = len(bus.of("fgc.camera.trigger.v1"))
        cpu_pct = cpu.percent()
        rss1 = {n: memory_mib(p) for n, p in pids.items()}
        for name, spy in spies.items():
            if (out := spy.stop()) is not None:
                rep.detail(f"profile_{name}", summarise(out))
                print_summary(f"{name} (capture loop)", summarise(out))
        for nice in (ENCODER_NICE, 0):
            load = encode_load(nice)
            try:
                time.sleep(2.0)  # the encodes under way before the window opens
                start, k0 = time.monotonic(), len(bus.of("fgc.camera.trigger.v1"))
                bus.wait(
                    lambda k0=k0: len(bus.by_type.get("fgc.camera.trigger.v1", [])) >= k0 + load_want + 1,
                    30 + load_want * 1.5,
                    f"{load_want} settles under encode load (nice {nice})",
                )
                windows[nice] = (start, time.monotonic())
            finally:
                stop_load(load)
    finally:
        bus.close()
        stack.stop_all()
        broker.stop()
        remove(work)
    with bus.cond:
        msgs = sorted((m for ms in bus.by_type.values() for m in ms), key=lambda m: m.at)
    loaded = {nice: [m for m in msgs if a - 1.0 <= m.at <= b] for nice, (a, b) in windows.items()}
    loaded_r = {nice: analyse(ms, args.settle_ms, period_ms, windows[nice][0]) for nice, ms in loaded.items()}
    msgs = [m for m in msgs if t0 - 1.0 <= m.at <= t0 + elapsed]
    r = analyse(msgs, args.settle_ms, period_ms, t0)
    ev, tick, strict, stamp = (summary(r[k]) for k in ("event", "tick", "strict", "from_stamp"))
    late = sum(1 for x in r["late_lines"] if x >= 1)
    cpm = (n1 - n0) / elapsed * 60
    print(
        f"settle -> trigger: {ev['n']} settles at {args.telemetry_hz} Hz telemetry, settle_ms {args.settle_ms} "
        f"({periods_needed(args.settle_ms, period_ms)} line periods), {elapsed:.0f} s"
    )
    print(f"  completing line -> trigger (event driven, measured): {fmt_summary(ev)}")
    print(f"  gateway's line stamp -> trigger:                     {fmt_summary(stamp)}")
    print(f"  10 ms polling tick (simulated on the same lines):    {fmt_summary(tick)}")
    print(f"  strict elapsed >= settle_ms on receive times (sim.): {fmt_summary(strict)}; a line late in {late}")
    print(f"  triggers before the completing line: {r['early']}; settles not matched: {r['unmatched']}")
    print(f"  capture cycles (no cameras): {cpm:.0f}/min; CPU % of a core: {cpu_pct}")
    goal = 5.0
    rep.add(
        "settle.trigger.p99",
        "settle -> trigger p99",
        ev["p99"],
        "ms",
        2,
        "5 ms",
        ev["p99"] / goal,
        "p99 <= 5 ms",
        ev["p99"] <= goal,
        f"n={ev['n']}, {args.telemetry_hz} Hz",
    )
    rep.add(
        "settle.trigger.p50",
        "settle -> trigger p50",
        ev["p50"],
        "ms",
        2,
        f"tick p50 {tick['p50']:.1f} ms",
        ev["p50"] / tick["p50"] if tick["p50"] else None,
        note="ratio: event-driven / 10 ms tick",
    )
    rep.add("settle.tick.p99", "  10 ms tick (simulated) p99", tick["p99"], "ms", 2, "baseline", note="same lines")
    rep.add(
        "settle.strict.p99",
        "  before the fix (simulated) p99",
        strict["p99"],
        "ms",
        2,
        "baseline",
        note=f"{late} of {strict['n']} a line late",
    )
    rep.add(
        "settle.early",
        "  triggers before the completing line",
        float(r["early"]),
        "",
        2,
        "0",
        goal="0",
        met=r["early"] == 0,
    )
    rep.add("settle.cycles_per_min", "motion loop, captures/min (no cameras)", cpm, "/min", None, note="0.2 deg moves")
    for name in SERVICES:
        rep.add(f"settle.cpu.{name}", f"  CPU {name} (capture loop, {args.telemetry_hz} Hz)", cpu_pct.get(name), "%")
    for nice, lr in loaded_r.items():
        lev, ltick = summary(lr["event"]), summary(lr["tick"])
        print(
            f"  under two encodes at nice {nice}: {fmt_summary(lev)}; 10 ms tick on the same lines {fmt_summary(ltick)}"
        )
        rep.add(
            f"settle.loaded_nice{nice}.p99",
            f"  settle -> trigger p99, 2 encodes at nice {nice}",
            lev["p99"],
            "ms",
            2,
            f"tick p99 {ltick['p99']:.1f} ms",
            lev["p99"] / ltick["p99"] if ltick["p99"] else None,
            note=f"n={lev['n']}, p50 {lev['p50']:.1f} ms; ratio: event-driven / 10 ms tick"
            + ("; the encoder-worker's default" if nice == ENCODER_NICE else ""),
        )
        rep.detail(f"settle_loaded_nice{nice}", {"event": lev, "tick": ltick, "early": lr["early"]})
    rep.detail("settle", {"event": ev, "from_stamp": stamp, "tick": tick, "strict": strict, "early": r["early"]})
    rep.detail("late_lines_histogram", {str(k): r["late_lines"].count(k) for k in sorted(set(r["late_lines"]))})
    rep.detail("cpu_percent", cpu_pct)
    rep.detail("rss_mib", {"start": rss0, "end": rss1})
    rep.write(args.json)


if __name__ == "__main__":
    main()
