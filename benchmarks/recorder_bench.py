"""Benchmark: events/s the recorder stores from a real Mosquitto (prints figures, asserts nothing).

  live     the recorder runs while N QoS 1 events are published as fast as possible; rate = N / (time
           from the first publish until the database holds all N)
  backlog  the recorder is stopped, N events are queued by the broker for its persistent session, then
           it starts; rate = N / (time from its start until all N are stored)
The recorder runs as its own process (python -m recorder), like in `make run`.
By default the broker saves its persistence file every 60 s, so the figures are the recorder's; with
--broker-conf test it uses deploy/mosquitto/test.conf, whose autosave_on_changes + autosave_interval 1
rewrites the whole persistence file after every queued message (the broker then dominates).
Run: .venv/bin/python benchmarks/recorder_bench.py [--events N] [--synchronous FULL|NORMAL] [--broker-conf test]
"""

from __future__ import annotations

import argparse
import json
import platform
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import paho.mqtt.client as mqtt

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fgc_common.envelope import make_envelope  # noqa: E402
from tests.fixtures.broker import BASE_CONF, Broker  # noqa: E402

TIMED_SAVE = """allow_anonymous true
persistence true
autosave_interval 60
max_queued_messages 1000000
max_inflight_messages 100
"""


class BenchBroker(Broker):
    """The test fixture's broker with a chosen base configuration."""

    base_conf: str = TIMED_SAVE

    def start(self) -> BenchBroker:
        import tests.fixtures.broker as fx

        saved = fx.BASE_CONF
        tmp = self.workdir.parent / "base.conf"
        self.workdir.mkdir(parents=True, exist_ok=True)
        tmp.write_text(self.base_conf)
        fx.BASE_CONF = tmp
        try:
            super().start()
        finally:
            fx.BASE_CONF = saved
        return self


TOPIC = "fgc/rig1/motor/cmd"


def count(db: Path) -> int:
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            return conn.execute("SELECT count(*) FROM events WHERE source='fgc/rig1/bench'").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


def wait_count(db: Path, n: int, timeout: float = 600) -> float:
    deadline = time.monotonic() + timeout
    while count(db) < n:
        if time.monotonic() > deadline:
            raise TimeoutError(f"only {count(db)} of {n} stored")
        time.sleep(0.02)
    return time.monotonic()


def publish(client: mqtt.Client, n: int, start_seq: int) -> float:
    """Publishes n events; returns seconds until the broker acknowledged all of them."""
    t0 = time.monotonic()
    infos = []
    for i in range(n):
        env = make_envelope(
            "fgc/rig1/bench",
            "fgc.motor.cmd.v1",
            {"command_id": f"b{i}", "action": "move", "yaw_deg": 1.0, "pitch_deg": 2.0},
            start_seq + i,
        )
        infos.append(client.publish(TOPIC, json.dumps(env), qos=1))
    for info in infos:
        info.wait_for_publish(120)
    return time.monotonic() - t0


def start_recorder(cfg: Path, log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "recorder", "--config", str(cfg)],
        cwd=REPO,
        stdout=open(log, "ab"),
        stderr=subprocess.STDOUT,
    )


def wait_online(client_msgs: list, timeout: float = 20) -> None:
    deadline = time.monotonic() + timeout
    while not any(b'"online"' in m for m in client_msgs):
        if time.monotonic() > deadline:
            raise TimeoutError("recorder did not come online")
        time.sleep(0.05)
    client_msgs.clear()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--events", type=int, default=20000)
    ap.add_argument("--synchronous", choices=["FULL", "NORMAL"], default="FULL")
    ap.add_argument("--broker-conf", choices=["timed", "test"], default="timed")
    args = ap.parse_args()
    n = args.events
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        broker = BenchBroker(tmp / "mosquitto")
        broker.base_conf = TIMED_SAVE if args.broker_conf == "timed" else BASE_CONF.read_text()
        broker.start()
        db = tmp / "events.sqlite"
        cfg = tmp / "rig.toml"
        cfg.write_text(
            f'[rig]\nname = "rig1"\n[broker]\nhost = "{broker.host}"\nport = {broker.port}\n'
            f'credentials_dir = "{broker.credentials_dir}"\n'
            f'[logging]\nlevel = "WARNING"\n'
            f'[recorder]\ndb_path = "{db}"\nsynchronous = "{args.synchronous}"\n'
        )
        status: list[bytes] = []
        client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="bench-pub", protocol=mqtt.MQTTv5)
        client.username_pw_set(*broker.login("bench-pub"))  # a test-only user
        client.max_inflight_messages_set(1000)
        client.max_queued_messages_set(0)
        client.on_message = lambda c, u, m: status.append(m.payload)
        client.connect(broker.host, broker.port)
        client.subscribe("fgc/rig1/recorder/status", qos=1)
        client.loop_start()
        try:
            rec = start_recorder(cfg, tmp / "recorder.log")
            wait_online(status)
            t0 = time.monotonic()
            pub_s = publish(client, n, 1)
            live_s = wait_count(db, n) - t0
            rec.terminate()
            rec.wait(30)
            backlog_pub_s = publish(client, n, n + 1)
            t1 = time.monotonic()
            rec = start_recorder(cfg, tmp / "recorder.log")
            backlog_s = wait_count(db, 2 * n) - t1
            rec.terminate()
            rec.wait(30)
        finally:
            client.loop_stop()
            client.disconnect()
            broker.stop()
        print(
            f"recorder benchmark ({platform.machine()}, {platform.python_version()}, "
            f"SQLite {sqlite3.sqlite_version}, synchronous={args.synchronous}, broker conf {args.broker_conf}, "
            f"{n} events each)"
        )
        print(f"  live:    {n / live_s:8.0f} events/s stored  (publisher got all PUBACKs in {pub_s:.2f} s)")
        print(
            f"  backlog: {n / backlog_s:8.0f} events/s stored  (incl. process start; queued by the broker "
            f"in {backlog_pub_s:.2f} s)"
        )


if __name__ == "__main__":
    main()
