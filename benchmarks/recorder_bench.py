"""Benchmark, target 4: the event store. Sustained ingest of telemetry-sized events through Mosquitto into
the recorder with nothing lost (sent vs stored), beside Mosquitto's own throughput for the same messages;
catalog and trace queries at 1 million stored events; replay speed.

  ingest   the recorder runs as its own process (synchronous FULL, as in `make run`); N telemetry
           envelopes are published at QoS 1 as fast as the broker takes them (mosquitto_pub -l, 1000 in
           flight: a Python publisher on the same two cores tops out at ~5,000/s, near the recorder's own
           rate); rate = N / (first publish -> the database holds all N); lost = N - stored. Twice: with the rig's broker config
           (deploy/mosquitto/test.conf, persistence saved every second) and with the broker saving every
           60 s, which leaves the recorder itself as the limit
  ceiling  mosquitto_sub -C N and mosquitto_pub -l (QoS 1, 1000 in flight) flooding the same N payloads
           through the same broker: what the bus itself carries to one subscriber; and a bare paho
           subscriber (MQTT v5, manual ack, as the recorder) that only acks, then also validates each
           message with SchemaStore.parse: where the Python side's own ceiling is; and the recorder's
           writer fed the same N messages from memory in full batches (Recorder.flush: classify,
           validate, insert, gaps, commit; synchronous FULL, no MQTT): the rate a receiver that cost
           nothing would leave, i.e. what a receiver outside Python could reach at best
  queries  a 1,000,000-event database built with the recorder's own store code (EventStore.insert_events)
           in big transactions, a rig's mix (telemetry at 20 Hz, a capture of 4 cameras every 2 s); then
           the catalog (newest page, a 10-minute range, one capture) and traces (one capture's events,
           a minute of telemetry) from recorder.query, each repeated, p99
  replay   recorder.replay of 20,000 stored events as fast as possible (speed 0) to another rig name
With --profile DIR the recorder's ingest is sampled with py-spy (collapsed stacks in DIR).

usage: .venv/bin/python benchmarks/recorder_bench.py [--events 30000] [--db-events 1000000]
"""

from __future__ import annotations

import json
import random
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _profile import Sampler, print_summary, summarise
from _report import Report, scaled, suite_args
from _rig import REPO, Broker, broker_config, bus_settings, cli_login, dump_toml, raw_client, remove, workdir
from _stats import percentile

from fgc_common.config import BrokerSettings, LoggingSettings, RigSettings, ServiceConfig
from fgc_common.envelope import make_envelope
from fgc_testing.fakebus import FakeBroker, FakeBus
from recorder import query
from recorder.classify import EventRow, Received
from recorder.config import RecorderSettings
from recorder.replay import replay
from recorder.service import Recorder
from recorder.store import EventStore

TOPIC = "fgc/rig1/motor/telemetry"
SOURCE = "fgc/rig1/motor_gateway"
GOAL_RATE, GOAL_QUERY_MS = 10_000, 50.0


def telemetry(i: int, unix_ms: int) -> dict:
    def axis(counts: int) -> dict:
        return {
            "state": "idle",
            "counts": counts,
            "degrees": counts / 100.0,
            "flags": 17,
            "standstill": True,
            "fault": False,
            "limit_low": False,
            "limit_high": False,
            "homed": True,
        }

    return {"yaw": axis(i % 3000), "pitch": axis(i % 900), "received_unix_ms": unix_ms, "malformed_lines": 0}


def payloads(n: int, source: str = "fgc/rig1/bench", t0_ms: int | None = None) -> list[bytes]:
    t0 = int(time.time() * 1000) if t0_ms is None else t0_ms
    return [
        json.dumps(
            make_envelope(source, "fgc.motor.telemetry.v1", telemetry(i, t0 + i), i + 1, time_ms=t0 + i),
            separators=(",", ":"),
        ).encode()
        for i in range(n)
    ]


def _autosave_60_s(conf: str) -> str:
    assert "autosave_interval 1\n" in conf, "the rig's broker config no longer saves every second"
    return conf.replace("autosave_interval 1\n", "autosave_interval 60\n")


class TimedSaveBroker(Broker):
    """The fixture's broker (its access control too) with its persistence saved every 60 s, not every second."""

    def __post_init__(self) -> None:
        super().__post_init__()
        self.conf_edit = _autosave_60_s


def count(db: Path, source: str) -> int:
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            return conn.execute("SELECT count(*) FROM events WHERE source = ?", (source,)).fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


# ---- ingest -----------------------------------------------------------------------------------------
def ingest(work: Path, broker: Broker, msgs: list[bytes], profile: Path | None) -> dict:
    work = Path(tempfile.mkdtemp(prefix="ingest-", dir=work))
    db = work / "ingest.sqlite"
    cfg = work / "recorder.toml"
    tables = {"rig": {"name": "rig1"}, "logging": {"level": "WARNING"}, "recorder": {"db_path": str(db)}}
    cfg.write_text(dump_toml(broker_config(broker, tables)))
    status: list[bytes] = []
    client = raw_client(broker, "bench-ingest")
    client.on_message = lambda c, u, m: status.append(m.payload)
    client.connect(broker.host, broker.port)
    client.subscribe("fgc/rig1/recorder/status", qos=1)
    client.loop_start()
    log = open(work / "recorder.log", "ab")
    rec = subprocess.Popen(
        [sys.executable, "-m", "recorder", "--config", str(cfg)], cwd=REPO, stdout=log, stderr=subprocess.STDOUT
    )
    spy = None
    try:
        deadline = time.monotonic() + 30
        while not any(b'"online"' in s for s in status):
            if time.monotonic() > deadline or rec.poll() is not None:
                raise RuntimeError(f"recorder did not come online; see {work / 'recorder.log'}")
            time.sleep(0.05)
        if profile is not None:
            spy = Sampler(rec.pid, profile / "recorder-ingest.txt", rate=200).start()
        n = len(msgs)
        assert not any(b"\n" in m for m in msgs), "mosquitto_pub -l sends one message a line"
        # the C client publishes: a Python publisher on the same two cores tops out near the recorder's rate
        cmd = ["mosquitto_pub", *cli_login(broker, "bench-ingest-pub"), "-t", TOPIC, "-q", "1", "-l", "-M", "1000"]
        t0 = time.monotonic()
        subprocess.run(cmd, input=b"\n".join(msgs) + b"\n", timeout=300, check=True)
        published = time.monotonic() - t0
        deadline = time.monotonic() + max(60.0, n / 500)
        stored = 0
        while time.monotonic() < deadline:
            stored = count(db, "fgc/rig1/bench")
            if stored >= n:
                break
            time.sleep(0.02)
        elapsed = time.monotonic() - t0
        time.sleep(0.5)
        stored = count(db, "fgc/rig1/bench")
    finally:
        if spy is not None and (out := spy.stop()) is not None:
            print_summary("recorder ingest", summarise(out))
        client.loop_stop()
        client.disconnect()
        rec.terminate()
        rec.wait(30)
    return {
        "events": n,
        "stored": stored,
        "lost": n - stored,
        "rate": round(stored / elapsed, 1),
        "offered_rate": round(n / published, 1),
        "seconds": round(elapsed, 2),
    }


def paho_ceiling(broker: Broker, msgs: list[bytes], parse: bool) -> float:
    """Msg/s into a bare paho subscriber (MQTT v5, manual ack like the recorder) that only acks, or also
    parses and validates each message as the recorder's classify does: the Python client's own ceiling."""
    from fgc_common.schemas import store

    schemas = store()
    n, got, done = len(msgs), [0], threading.Event()
    topic = "fgc/rig1/bench/paho"
    c = raw_client(broker, f"bench-paho-{parse}", manual_ack=True)

    def on_message(client, userdata, m) -> None:
        if parse:
            schemas.parse(m.payload)
        client.ack(m.mid, m.qos)
        got[0] += 1
        if got[0] >= n:
            done.set()

    subscribed = threading.Event()
    c.on_message = on_message
    c.on_subscribe = lambda *a: subscribed.set()
    c.connect(broker.host, broker.port)
    c.subscribe(topic, qos=1)
    c.loop_start()
    subscribed.wait(10)
    t0 = time.monotonic()
    cmd = ["mosquitto_pub", *cli_login(broker, "bench-paho-pub"), "-t", topic, "-q", "1", "-l", "-M", "1000"]
    subprocess.Popen(cmd, stdin=subprocess.PIPE).communicate(b"\n".join(msgs) + b"\n", timeout=300)
    done.wait(300)
    rate = got[0] / (time.monotonic() - t0)
    c.loop_stop()
    c.disconnect()
    return round(rate, 1)


def writer_ceiling(work: Path, msgs: list[bytes]) -> float:
    """Events/s through the recorder's own writer (Recorder.flush) fed from memory, no MQTT: every message
    classified, validated, inserted and gap-tracked, a commit (synchronous FULL) a batch of batch_max (500):
    the batches the writer takes when a receiver keeps its inbox full."""
    db = Path(tempfile.mkdtemp(prefix="writer-", dir=work)) / "writer.sqlite"
    cfg = ServiceConfig(
        path=db.with_suffix(".toml"),
        rig=RigSettings(name="rig1"),
        broker=BrokerSettings(),
        logging=LoggingSettings(level="WARNING"),
        service=RecorderSettings(db_path=str(db)),
        table="recorder",
    )
    rec = Recorder(cfg, bus=FakeBus(FakeBroker(), "rig1", "recorder"))
    batch = cfg.service.batch_max
    rec.store.open()
    try:
        now = int(time.time() * 1000)
        items = [(None, Received(TOPIC, m, False, now)) for m in msgs]
        t0 = time.perf_counter()
        for i in range(0, len(items), batch):
            rec.flush(items[i : i + batch])
        elapsed = time.perf_counter() - t0
    finally:
        rec.store.close()
    stored = count(db, "fgc/rig1/bench")
    if stored != len(msgs):
        raise RuntimeError(f"the writer stored {stored} of {len(msgs)}")
    return round(len(msgs) / elapsed, 1)


def mosquitto_ceiling(broker: Broker, msgs: list[bytes]) -> dict:
    """mosquitto_sub -C n subscribed; mosquitto_pub -l floods the n lines; rate = n / (pub start -> sub exit)."""
    n = len(msgs)
    topic = "fgc/rig1/bench/flood"
    sub = subprocess.Popen(
        ["mosquitto_sub", *cli_login(broker, "bench-flood-sub"), "-t", topic, "-q", "1", "-C", str(n)],
        stdout=subprocess.DEVNULL,
    )
    time.sleep(0.5)  # subscribed
    t0 = time.monotonic()
    pub = subprocess.Popen(
        ["mosquitto_pub", *cli_login(broker, "bench-flood-pub"), "-t", topic, "-q", "1", "-l", "-M", "1000"],
        stdin=subprocess.PIPE,
    )
    pub.communicate(b"\n".join(msgs) + b"\n", timeout=300)
    try:
        sub.wait(120)
    except subprocess.TimeoutExpired:
        sub.kill()
        return {"rate": None, "note": "mosquitto_sub did not get every message"}
    return {"rate": round(n / (time.monotonic() - t0), 1), "payload_bytes": round(sum(map(len, msgs)) / n)}


# ---- a million events ----------------------------------------------------------------------------------
_AXIS = (
    '{{"state":"idle","counts":{c},"degrees":{d},"flags":17,"standstill":true,"fault":false,'
    '"limit_low":false,"limit_high":false,"homed":true}}'
)
_TELEMETRY = (
    '{{"specversion":"1.0","id":"{id}","source":"' + SOURCE + '","type":"fgc.motor.telemetry.v1","time":"{time}",'
    '"datacontenttype":"application/json","dataschema":"urn:fgc:schema:fgc.motor.telemetry.v1","sequence":{seq},'
    '"data":{{"yaw":'
    + _AXIS.replace("{c}", "{yc}").replace("{d}", "{yd}")
    + ',"pitch":'
    + _AXIS.replace("{c}", "{pc}").replace("{d}", "{pd}")
    + ',"received_unix_ms":{ms},"malformed_lines":0}}}}'
)


class _Clock:
    """RFC 3339 ms strings without a datetime per event (the database build makes a million)."""

    def __init__(self) -> None:
        self._sec, self._base = -1, ""

    def iso(self, ms: int) -> str:
        sec, rest = divmod(ms, 1000)
        if sec != self._sec:
            self._sec, self._base = sec, time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(sec))
        return f"{self._base}.{rest:03d}Z"


def build_db(path: Path, total: int) -> dict:
    """A rig's event mix written with the recorder's own EventStore, in transactions of 20,000 rows.

    Telemetry (four fifths of it) is written from a template, the capture events with make_envelope: the
    payloads are what the services publish, made fast enough for a million in seconds."""
    store = EventStore(path, "NORMAL")
    store.open()
    t0 = time.monotonic()
    start_ms = 1_790_000_000_000
    clock = _Clock()
    rows: list[EventRow] = []
    n = seq_gw = seq_sched = seq_cam = seq_enc = 0
    captures: list[str] = []
    tick = 0

    def add(source: str, etype: str, topic: str, data: dict, seq: int, ms: int, cid: str | None = None) -> None:
        nonlocal n
        env = make_envelope(source, etype, data, seq, time_ms=ms, event_id=f"{n:08x}-0000-7000-8000-{ms:012x}")
        rows.append(
            EventRow(
                env["id"],
                etype,
                source,
                seq,
                env["time"],
                ms,
                ms + 2,
                topic,
                False,
                cid,
                json.dumps(env, separators=(",", ":")).encode(),
            )
        )
        n += 1

    while n < total:
        ms = start_ms + tick * 50  # 20 Hz telemetry
        seq_gw += 1
        eid, iso = f"{n:08x}-0000-7000-8000-{ms:012x}", clock.iso(ms)
        yc, pc = tick % 3000, tick % 900
        payload = _TELEMETRY.format(id=eid, time=iso, seq=seq_gw, yc=yc, yd=yc / 100, pc=pc, pd=pc / 100, ms=ms)
        rows.append(
            EventRow(
                eid, "fgc.motor.telemetry.v1", SOURCE, seq_gw, iso, ms, ms + 2, TOPIC, False, None, payload.encode()
            )
        )
        n += 1
        if tick % 40 == 0:  # a capture every 2 s: trigger, 4 frames, 4 stored
            cid = f"cap-{tick // 40:08d}"
            captures.append(cid)
            seq_sched += 1
            trig = {"capture_id": cid, "unix_ms": ms, "yaw_deg": 1.0, "pitch_deg": 2.0, "yaw_counts": 100}
            add("fgc/rig1/scheduler", "fgc.camera.trigger.v1", "fgc/rig1/camera/cmd/trigger", trig, seq_sched, ms, cid)
            for c in range(4):
                seq_cam += 1
                frame = {
                    "capture_id": cid,
                    "label": f"cam{c}",
                    "spool_path": f"/run/spool/{cid}.cam{c}.frame",
                    "width": 2448,
                    "height": 2048,
                    "pixel_format": "Mono8",
                    "unix_ms": ms,
                    "yaw_deg": 1.0,
                    "pitch_deg": 2.0,
                    "frame_id": tick,
                }
                add(
                    "fgc/rig1/camera_service",
                    "fgc.camera.frame.v1",
                    f"fgc/rig1/camera/cam{c}/frame",
                    frame,
                    seq_cam,
                    ms + 90,
                    cid,
                )
                seq_enc += 1
                stored = {
                    "capture_id": cid,
                    "label": f"cam{c}",
                    "path": f"/data/cam{c}/{ms}.jxl",
                    "unix_ms": ms,
                    "yaw_deg": 1.0,
                    "pitch_deg": 2.0,
                    "width": 2048,
                    "height": 2448,
                    "bytes": 2_500_000,
                    "encode_ms": 240.0,
                    "thumbnail_path": f"/data/cam{c}/{ms}.thumb.jpg",
                    "frame_id": tick,
                }
                add(
                    "fgc/rig1/encoder_worker_bench",
                    "fgc.image.stored.v1",
                    f"fgc/rig1/image/cam{c}/stored",
                    stored,
                    seq_enc,
                    ms + 400 + 250 * c,
                    cid,
                )
        tick += 1
        if len(rows) >= 20_000 or n >= total:
            with store.transaction():
                store.insert_events(rows)
            rows = []
    store.close()
    return {
        "events": n,
        "captures": captures,
        "seconds": round(time.monotonic() - t0, 1),
        "start_ms": start_ms,
        "end_ms": start_ms + tick * 50,
        "bytes": path.stat().st_size,
    }


def timed_queries(path: Path, info: dict, reps: int) -> dict[str, dict]:
    conn = query.connect(path)
    rnd = random.Random(1)
    t_lo, t_hi = info["start_ms"], info["end_ms"]
    caps = info["captures"]

    def window(length_ms: int) -> tuple[int, int]:
        a = rnd.randrange(t_lo, t_hi - length_ms)
        return a, a + length_ms

    cases = {
        "catalog newest 50": lambda: query.captures(conn, limit=50),
        "catalog 10 min range": lambda: query.captures(conn, since_ms=(w := window(600_000))[0], until_ms=w[1]),
        "catalog one capture": lambda: query.captures(conn, capture_id=rnd.choice(caps)),
        "trace one capture": lambda: query.events(conn, capture_id=rnd.choice(caps)),
        "trace 1 min telemetry": lambda: query.events(
            conn, types=["fgc.motor.telemetry.v1"], since_ms=(w := window(60_000))[0], until_ms=w[1]
        ),
        "newest 100 events": lambda: query.events(conn, limit=100, newest_first=True),
    }
    out = {}
    for name, fn in cases.items():
        times, rows = [], 0
        fn()  # warm the page cache, as a dashboard that keeps running would
        for _ in range(reps):
            t0 = time.perf_counter()
            rows = len(fn())
            times.append((time.perf_counter() - t0) * 1000)
        out[name] = {"p50": round(percentile(times, 50), 2), "p99": round(percentile(times, 99), 2), "rows": rows}
    conn.close()
    return out


def replay_rate(path: Path, broker: Broker, info: dict, n: int) -> dict:
    conn = query.connect(path)
    first_ms = info["start_ms"] + (info["end_ms"] - info["start_ms"]) // 3
    rows = conn.execute(
        "SELECT time_ms FROM events WHERE time_ms >= ? ORDER BY time_ms LIMIT 1 OFFSET ?", (first_ms, n - 1)
    ).fetchone()
    until = rows[0] + 1 if rows else None
    t0 = time.monotonic()
    res = replay(
        conn,
        bus_settings(broker),  # as the broker user `replay`
        from_rig="rig1",
        to_rig="replaybench",
        speed=0,
        since_ms=first_ms,
        until_ms=until,
    )
    elapsed = time.monotonic() - t0
    conn.close()
    return {"published": res.published, "acknowledged": res.acknowledged, "rate": round(res.published / elapsed, 1)}


def ingest_rows(rep: Report, ing_rig: dict, ing: dict, ceil: dict) -> None:
    """The ingest rows: the goal's (the rig's broker config) and its ceilings, measured in the same run."""
    rate = ing_rig["rate"]
    rep.add(
        "store.ingest.rig_broker.rate",
        "recorder ingest, events/s, 0 lost (the rig's broker config)",
        rate,
        "/s",
        4,
        f"{GOAL_RATE:,}/s",
        rate / GOAL_RATE,
        ">= 10,000/s, 0 lost",
        rate >= GOAL_RATE and ing_rig["lost"] == 0,
        f"lost {ing_rig['lost']} of {ing_rig['events']}; broker persistence saved every second",
    )
    rep.add(
        "store.ingest.rate",
        "  the same with the broker saving every 60 s",
        ing["rate"],
        "/s",
        4,
        f"{GOAL_RATE:,}/s",
        ing["rate"] / GOAL_RATE,
        note=f"lost {ing['lost']} of {ing['events']}",
    )
    if ceil.get("rate"):
        rep.add(
            "store.mosquitto.rate",
            "  Mosquitto alone, pub -> sub, msg/s",
            ceil["rate"],
            "/s",
            4,
            "ceiling",
            rate / ceil["rate"],
            note="ratio: recorder / Mosquitto",
        )
    rep.add(
        "store.paho.rate",
        "  a bare paho subscriber (v5, manual ack), msg/s",
        ceil["paho_ack_only"],
        "/s",
        4,
        "Python's ceiling",
        rate / ceil["paho_ack_only"],
        note="ratio: recorder / it",
    )
    rep.add(
        "store.paho_validate.rate",
        "  the same + SchemaStore.parse per message",
        ceil["paho_validate"],
        "/s",
        4,
        note="jsonschema-rs decides, as in the recorder",
    )
    rep.add(
        "store.writer_only.rate",
        "  the recorder's writer fed from memory (no MQTT), events/s",
        ceil["writer_only"],
        "/s",
        4,
        "a free receiver's best",
        rate / ceil["writer_only"],
        note="ratio: recorder / it; full batches (batch_max), synchronous FULL",
    )


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--events", type=int, default=30_000)
    ap.add_argument("--db-events", type=int, default=1_000_000)
    ap.add_argument("--profile", type=Path, help="sample the recorder's ingest with py-spy into this directory")
    ap.add_argument("--ingest-only", action="store_true", help="the ingest runs and their ceilings only")
    args = ap.parse_args()
    rep = Report("store")
    work = workdir("store")
    broker = Broker(work / "mosquitto").start()
    timed = TimedSaveBroker(work / "mosquitto-timed").start()
    n = scaled(args.events, args.scale, 1000)
    msgs = payloads(n)
    try:
        # the goal's run first (the rig's broker config), then the one with the broker's saves out of the way
        ing_rig = ingest(work, broker, msgs, args.profile)
        ing = ingest(work, timed, payloads(n), None)
        ceil = mosquitto_ceiling(broker, payloads(n, "fgc/rig1/flood"))
        ceil["paho_ack_only"] = paho_ceiling(broker, msgs, parse=False)
        ceil["paho_validate"] = paho_ceiling(broker, msgs, parse=True)
        ceil["writer_only"] = writer_ceiling(work, payloads(n))
        timed.stop()
        if args.ingest_only:
            info, queries, rp = {}, {}, {}
        else:
            db = work / "million.sqlite"
            info = build_db(db, scaled(args.db_events, args.scale, 10_000))
            queries = timed_queries(db, info, scaled(50, args.scale, 10))
            rp = replay_rate(db, broker, info, scaled(20_000, args.scale, 1000))
    finally:
        timed.stop()
        broker.stop()
        remove(work)
    size = round(sum(map(len, msgs)) / n)
    print(
        f"ingest, the rig's broker config (persistence saved every second): {ing_rig['stored']} of "
        f"{ing_rig['events']} telemetry events ({size} B) stored at {ing_rig['rate']:.0f}/s (published at "
        f"{ing_rig['offered_rate']:.0f}/s), lost {ing_rig['lost']}"
    )
    print(f"  with the broker saving every 60 s: {ing['rate']:.0f}/s, lost {ing['lost']} of {ing['events']}")
    print(f"mosquitto_pub -> mosquitto_sub, same payloads, QoS 1: {ceil.get('rate')} msg/s")
    print(
        f"a bare paho subscriber: {ceil['paho_ack_only']:.0f} msg/s acking only, {ceil['paho_validate']:.0f} msg/s "
        f"with SchemaStore.parse per message"
    )
    print(f"the recorder's writer fed from memory (no MQTT): {ceil['writer_only']:.0f} events/s")
    if args.ingest_only:
        rep.detail("ingest", ing)
        rep.detail("ingest_rig_broker", ing_rig)
        rep.detail("mosquitto", ceil)
        ingest_rows(rep, ing_rig, ing, ceil)
        rep.write(args.json)
        return
    print(
        f"database: {info['events']} events in {info['seconds']} s with EventStore "
        f"({info['events'] / info['seconds']:.0f}/s), {info['bytes'] / 2**20:.0f} MiB"
    )
    for name, q in queries.items():
        print(f"  {name:22} p50 {q['p50']:7.2f} ms  p99 {q['p99']:7.2f} ms  ({q['rows']} rows)")
    print(f"replay: {rp['published']} events at {rp['rate']:.0f}/s ({rp['acknowledged']} acknowledged)")
    ingest_rows(rep, ing_rig, ing, ceil)
    rep.add(
        "store.build.rate",
        "  EventStore inserts (no MQTT), events/s",
        info["events"] / info["seconds"],
        "/s",
        4,
        note=f"{info['events']:,} events, {info['bytes'] / 2**20:.0f} MiB",
    )
    for name, q in queries.items():
        key = name.replace(" ", "_")
        rep.add(
            f"store.query.{key}.p99",
            f"query at {info['events'] / 1e6:.1f}M events: {name} p99",
            q["p99"],
            "ms",
            4,
            f"{GOAL_QUERY_MS:.0f} ms",
            q["p99"] / GOAL_QUERY_MS,
            "p99 <= 50 ms",
            q["p99"] <= GOAL_QUERY_MS,
            f"{q['rows']} rows",
        )
    rep.add(
        "store.replay.rate",
        "replay as fast as possible, events/s",
        rp["rate"],
        "/s",
        4,
        note=f"{rp['published']} events, {rp['acknowledged']} acknowledged",
    )
    rep.detail("ingest", ing)
    rep.detail("ingest_rig_broker", ing_rig)
    rep.detail("mosquitto", ceil)
    rep.detail("database", {k: v for k, v in info.items() if k != "captures"})
    rep.detail("queries", queries)
    rep.detail("replay", rp)
    rep.write(args.json)


if __name__ == "__main__":
    main()
