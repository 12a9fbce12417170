"""Benchmark (figures, not pass/fail): motor cmd -> accepted latency over the bus, the telemetry rate,
and a 30/20 deg move from accepted to settled, over pty and TCP (motor-sim and motor-gateway as real
processes). The CPU the telemetry path costs is in telemetry_bench.py.

    .venv/bin/python benchmarks/motor_bench.py [--commands 30]

The broker config (deploy/mosquitto/test.conf) sets `set_tcp_nodelay true`; see docs/motor.md.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from _report import Report, scaled, suite_args
from _rig import login, rig_config
from _stats import summary

import tests.harness.broker as fb
from tests.harness.bus_probe import Probe
from tests.harness.stack import Stack

CMD = "fgc/rig1/motor/cmd"


def run(transport: str, tmp: Path, commands: int) -> dict:
    b = fb.Broker(tmp / "mq").start()
    user, password = login(b, "bench-probe")
    probe = Probe(b.host, b.port, client_id="bench-probe", username=user, password=password)
    over: dict = {"logging": {"level": "INFO"}}  # config/sim.toml's level, as this suite has always run
    if transport == "tcp":
        port = fb.free_port()
        over["motor_sim"] = {"tcp_port": port}
        over["motor_gateway"] = {"port": f"socket://127.0.0.1:{port}"}
    st = Stack(rig_config(tmp, b, **over), tmp / "logs")
    try:
        st.start("motor_sim")
        st.start("motor_gateway")
        probe.wait_type("fgc.motor.telemetry.v1", timeout=20)
        lat = []
        for i in range(commands):
            cid = f"b{i}"
            t0 = time.monotonic()
            probe.send(CMD, "fgc.motor.cmd.v1", {"command_id": cid, "action": "stop"})
            m = probe.wait_type("fgc.motor.event.v1", where=lambda m: m.data.get("command_id") == cid)[0]
            lat.append((m.at - t0) * 1000)
            time.sleep(0.1)  # the probe has no TCP_NODELAY: back-to-back sends would measure its Nagle
        n0, w0 = len(probe.of_type("fgc.motor.telemetry.v1")), time.monotonic()
        time.sleep(2)
        n1, w1 = len(probe.of_type("fgc.motor.telemetry.v1")), time.monotonic()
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
        return {
            "accepted": summary(lat),
            "telemetry_hz": round((n1 - n0) / (w1 - w0), 1),
            "move_s": round(done.at - acc.at, 2),
        }
    finally:
        st.stop_all()
        probe.close()
        b.stop()


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--commands", type=int, default=30)
    args = ap.parse_args()
    rep = Report("motor")
    with tempfile.TemporaryDirectory() as d:
        for transport in ("pty", "tcp"):
            sub = Path(d) / transport
            sub.mkdir()
            r = run(transport, sub, scaled(args.commands, args.scale, 5))
            a = r["accepted"]
            print(
                f"{transport}: cmd -> accepted p50 {a['p50']:.1f} ms p99 {a['p99']:.1f} ms (n={a['n']}); telemetry "
                f"{r['telemetry_hz']}/s; 30/20 deg move accepted -> settled {r['move_s']:.2f} s",
                flush=True,
            )
            rep.add(
                f"motor.{transport}.accepted.p99",
                f"motor cmd -> accepted p99 ({transport})",
                a["p99"],
                "ms",
                note=f"p50 {a['p50']:.1f} ms",
            )
            rep.add(
                f"motor.{transport}.move_s", f"  30/20 deg move, accepted -> settled ({transport})", r["move_s"], "s"
            )
            rep.detail(transport, r)
    rep.write(args.json)


if __name__ == "__main__":
    main()
