"""Benchmark (figures, not pass/fail): motor cmd -> accepted latency over the bus, telemetry rate,
gateway CPU, and a 30/20 deg move from accepted to settled, over pty and TCP.

    .venv/bin/python benchmarks/motor_bench.py

The broker config (deploy/mosquitto/test.conf) sets `set_tcp_nodelay true`; see docs/motor.md.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import tests.fixtures.broker as fb
from tests.conftest import SIM_CONFIG, _deep_merge, dump_toml
from tests.fixtures.bus_probe import Probe
from tests.fixtures.stack import Stack

CMD = "fgc/rig1/motor/cmd"


def cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().split(")")[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def run(transport: str, tmp: Path) -> str:
    b = fb.Broker(tmp / "mq").start()
    probe = Probe(b.host, b.port, client_id="bench-probe")
    over: dict = {
        "broker": b.client_config(),  # each service logs in with the test credentials
        "motor_sim": {"pty_link": str(tmp / "sim.pty")},
        "motor_gateway": {"port": str(tmp / "sim.pty")},
    }
    if transport == "tcp":
        port = fb.free_port()
        over["motor_sim"]["tcp_port"] = port
        over["motor_gateway"]["port"] = f"socket://127.0.0.1:{port}"
    with open(SIM_CONFIG, "rb") as f:
        (tmp / "rig.toml").write_text(dump_toml(_deep_merge(tomllib.load(f), over)))
    st = Stack(tmp / "rig.toml", tmp / "logs")
    try:
        st.start("motor_sim")
        st.start("motor_gateway")
        probe.wait_type("fgc.motor.telemetry.v1", timeout=20)
        lat = []
        for i in range(50):
            cid = f"b{i}"
            t0 = time.monotonic()
            probe.send(CMD, "fgc.motor.cmd.v1", {"command_id": cid, "action": "stop"})
            m = probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data.get("command_id") == cid)[0]
            lat.append((m.at - t0) * 1000)
            time.sleep(0.1)  # the probe has no TCP_NODELAY: back-to-back sends would measure its Nagle
        pid = st.procs["motor_gateway"].pid
        c0, n0, w0 = cpu_s(pid), len(probe.of_type("fgc.motor.telemetry.v1")), time.monotonic()
        time.sleep(5)
        c1, n1, w1 = cpu_s(pid), len(probe.of_type("fgc.motor.telemetry.v1")), time.monotonic()
        probe.send(CMD, "fgc.motor.cmd.v1", {"command_id": "mv", "action": "move", "yaw_deg": 30.0, "pitch_deg": 20.0})
        acc = probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data.get("command_id") == "mv")[0]

        def settled(m):
            d = m.data
            return (
                m.at > acc.at
                and d["yaw"]["standstill"]
                and d["pitch"]["standstill"]
                and abs(d["yaw"]["degrees"] - 30) < 0.05
                and abs(d["pitch"]["degrees"] - 20) < 0.05
            )

        done = probe.wait_type("fgc.motor.telemetry.v1", timeout=20, where=settled)[0]
        lat.sort()
        return (
            f"{transport}: cmd->accepted ms median {statistics.median(lat):.1f} p95 {lat[int(0.95 * len(lat)) - 1]:.1f} "
            f"max {lat[-1]:.1f}; telemetry {(n1 - n0) / (w1 - w0):.1f}/s; gateway cpu {100 * (c1 - c0) / (w1 - w0):.1f}%; "
            f"30/20 deg move accepted->settled {done.at - acc.at:.2f} s"
        )
    finally:
        st.stop_all()
        probe.close()
        b.stop()


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        for transport in ("pty", "tcp"):
            sub = Path(d) / transport
            sub.mkdir()
            print(run(transport, sub), flush=True)


if __name__ == "__main__":
    main()
