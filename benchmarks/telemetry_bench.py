"""Benchmark, target 6: the telemetry path. From a firmware line written to the serial port to its
telemetry event arriving on the bus, p50/p99, and the CPU each service spends on it at 20 Hz and 100 Hz.

This process is the firmware: it writes `ST` lines to a pty at an exact rate (absolute schedule) and
notes when each went out; the line's counts say which one an event is. Real processes read it: the
motor-gateway (pyserial on the pty's other end), the scheduler (paused: it still takes every telemetry
event) and the recorder (stores every one); Mosquitto between them. No capture runs, so the CPU figures
are what telemetry alone costs on the two cores the encoder shares.

usage: .venv/bin/python benchmarks/telemetry_bench.py [--seconds 10] [--rates 20,100]
"""

from __future__ import annotations

import os
import threading
import time
import tty
from pathlib import Path

from _profile import Sampler, print_summary, summarise
from _report import Report, suite_args
from _rig import BenchClient, Broker, CpuMeter, Stack, remove, rig_config, service_pids, wait_online, workdir
from _stats import fmt_summary, summary

import firmware_protocol as fw

SERVICES = ["motor_gateway", "scheduler", "recorder"]
CYCLE = 4000  # counts run 0..3999 (inside both axes' limits), then repeat


class Firmware:
    """Writes one ST line every 1/rate s to the pty master; remembers when line i (counts i % CYCLE) went out."""

    def __init__(self, master: int):
        self.master = master
        self.sent: dict[int, float] = {}
        self.rate = 20.0
        self.n = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def _run(self) -> None:
        due = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now < due:
                time.sleep(due - now)
                continue
            counts = self.n % CYCLE
            axis = fw.AxisStatus(fw.AxisState.IDLE, counts, int(fw.Flags.STANDSTILL))
            line = fw.format_status(fw.Status(axis, axis))
            self.sent[counts] = time.monotonic()
            os.write(self.master, line)
            self.n += 1
            due = max(due + 1.0 / self.rate, time.monotonic() - 1.0 / self.rate)


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rates", default="20,100")
    ap.add_argument("--profile", type=Path, help="py-spy every service at the highest rate into this directory")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    rep = Report("telemetry")
    work = workdir("telemetry")
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line editing: bytes as a UART would carry them
    broker = Broker(work / "mosquitto").start()
    config = rig_config(
        work,
        broker,
        motor_gateway={"port": os.ttyname(slave), "silence_timeout_s": 0.0},
        scheduler={"active": False, "restore_state": False, "restore_wait_s": 0.0},
    )
    stack = Stack(config, work / "logs")
    bus = BenchClient(broker, ("fgc/rig1/motor/telemetry", "fgc/rig1/+/status"), "bench-telemetry")
    firmware = Firmware(master)
    latency: dict[float, list[float]] = {r: [] for r in rates}
    current: list[float] = []

    def on_telemetry(m) -> None:
        if m.type == "fgc.motor.telemetry.v1":
            sent = firmware.sent.get(m.data["yaw"]["counts"])
            if sent is not None:
                current.append((m.at - sent) * 1000.0)

    bus.hooks.append(on_telemetry)
    results = {}
    try:
        firmware.start()
        for name in SERVICES:
            stack.start(name)
        wait_online(bus, SERVICES)
        pids = service_pids(stack, broker)
        for rate in rates:
            firmware.rate = rate
            time.sleep(2.0)  # the new rate settles in every queue
            current.clear()
            cpu = CpuMeter(pids)
            spies = {}
            if args.profile and rate == max(rates):
                spies = {n: Sampler(pids[n], args.profile / f"{n}-{rate:.0f}hz.txt").start() for n in SERVICES}
            n0 = firmware.n
            time.sleep(max(4.0, args.seconds * args.scale))
            results[rate] = {"cpu": cpu.percent(), "lines": firmware.n - n0}
            for name, spy in spies.items():
                if (out := spy.stop()) is not None:
                    rep.detail(f"profile_{name}", summarise(out))
                    print_summary(f"{name} at {rate:.0f} Hz telemetry", summarise(out))
            latency[rate] = list(current)
    finally:
        firmware.stop()
        bus.close()
        stack.stop_all()
        broker.stop()
        os.close(master)
        os.close(slave)
        remove(work)
    for rate in rates:
        s = summary(latency[rate])
        cpu = results[rate]["cpu"]
        total = sum(cpu.values())
        print(f"telemetry at {rate:.0f} Hz: firmware line -> event on the bus {fmt_summary(s)}")
        print(f"  CPU % of one core: {cpu} (sum {total:.0f} % of the 200 % two cores give)")
        rep.add(
            f"telemetry.{rate:.0f}hz.p99",
            f"firmware line -> bus p99 at {rate:.0f} Hz",
            s["p99"],
            "ms",
            6,
            note=f"p50 {s['p50']:.1f} ms, n={s['n']}",
        )
        for name, pct in cpu.items():
            rep.add(
                f"telemetry.{rate:.0f}hz.cpu.{name}", f"  CPU {name} at {rate:.0f} Hz", pct, "%", 6, note="of one core"
            )
        rep.detail(f"{rate:.0f}hz", {"latency": s, "cpu_percent": cpu, "lines": results[rate]["lines"]})
    rep.write(args.json)


if __name__ == "__main__":
    main()
