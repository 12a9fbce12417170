"""Benchmark (figures, not pass/fail): the fleet against a real site (PostgreSQL 15, SeaweedFS, Mosquitto).

- drain after an outage against toxiproxy's bandwidth cap, for images (S3 PUTs of a rig's sizes: 500 kB,
  two minutes of one camera) and events (COPY);
- central ingest: N rigs' uplinks shipping backlogs at once against PostgreSQL's own COPY of the same
  rows from a local file, in interleaved rounds of the same run, the best of each;
- live: a CamEvent published on a rig's broker, seen on the central broker through the bridge, p99.

    .venv/bin/python benchmarks/fleet_bench.py [--scale 0.3]
"""

from __future__ import annotations

import hashlib
import json
import random
import ssl
import threading
import time
from pathlib import Path

import _rig  # noqa: F401  (puts the repository on sys.path: tests.*)
import paho.mqtt.client as mqtt
import psycopg
from _report import Report, scaled, suite_args
from _rig import site_running
from _stats import summary

from fgc_common.envelope import make_envelope
from fgc_common.site_registry import SITE_VIEWER, render_bridge
from fgc_testing.fakebus import FakeBroker, FakeBus
from tests.fleet.toxiproxy import Toxiproxy
from tests.harness.broker import Broker
from tests.harness.bus_probe import Probe
from tests.harness.fakes import service_config
from tests.uplink.fakes import RigStore
from uplink.config import PostgresLink, S3Link, UplinkSettings
from uplink.core import StoreRow, staging_row
from uplink.pg_link import PgLink
from uplink.service import Uplink

AXIS = {"state": "idle", "counts": 0, "degrees": 0.0, "flags": 0, "standstill": True, "fault": False}


def rows(rig: str, n: int) -> list[StoreRow]:
    out = []
    for i in range(1, n + 1):
        env = make_envelope(f"fgc/{rig}/motor_gateway", "fgc.motor.telemetry.v1", {"yaw": AXIS, "pitch": AXIS,
                            "unix_ms": 1765593940000 + i}, i)  # fmt: skip
        out.append(StoreRow(i, env["id"], env["type"], env["source"], i, env["time"], json.dumps(env).encode()))
    return out


def pg_link(site, bundle, port: int | None = None) -> PgLink:
    s = PostgresLink(host="localhost", port=port or site.pg.port, database=site.settings.postgres.database,
                     password_file=str(bundle.file("postgres.password")))  # fmt: skip
    return PgLink(s, bundle.rig, str(bundle.file("ca.crt")))


def ingest(site, n_rigs: int, per_rig: int, tmp: Path, rounds: int = 3) -> dict:
    """N uplinks at once (each its own role, one transaction a batch) vs one COPY of the same rows, in
    interleaved rounds (new rig names each, so every key is new), the best of each side: a load change
    on a shared machine then hits both alike."""
    ours_s, copy_s = [], []
    for r in range(rounds):
        ours, copy = _ingest_round(site, [f"bench{r}x{i}" for i in range(n_rigs)], per_rig)
        ours_s.append(round(ours, 3))
        copy_s.append(round(copy, 3))
    total = n_rigs * per_rig
    ours, copy = min(ours_s), min(copy_s)
    return {"events": total, "ours_s": ours, "copy_s": copy, "ours_eps": round(total / ours),
            "copy_eps": round(total / copy), "rounds_ours_s": ours_s, "rounds_copy_s": copy_s}  # fmt: skip


def _ingest_round(site, rigs: list[str], per_rig: int) -> tuple[float, float]:
    batches = {rig: rows(rig, per_rig) for rig in rigs}
    links = {rig: pg_link(site, site.add_rig(rig)) for rig in batches}
    for link in links.values():
        link.connect()
    errors: list[BaseException] = []
    # each batch made COPY text first: in the field that is each rig's own CPU (the uplink makes the next
    # batch while one ships), not the site's; what is timed is the site taking N rigs' batches at once
    chunks = {rig: [(data[k : k + 2000], links[rig].stage(data[k : k + 2000])) for k in range(0, len(data), 2000)]
              for rig, data in batches.items()}  # fmt: skip

    def ship(rig: str) -> None:
        try:
            for chunk, block in chunks[rig]:
                links[rig].ship("telemetry", chunk, block)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=ship, args=(r,)) for r in batches]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ours = time.monotonic() - t0
    assert not errors, errors
    for link in links.values():
        link.close()
    # PostgreSQL's own COPY of the same rows (another rig name, so the keys are new) from a local file
    path = site.settings.path("bench-copy.tsv")
    lines = []
    for rig, data in batches.items():
        for r in data:
            t = staging_row(rig + "copy", r)
            lines.append("\t".join(str(x).replace("\\", "\\\\") for x in t))
    path.write_text("\n".join(lines) + "\n")
    path.chmod(0o644)
    with psycopg.connect(site.pg.admin_dsn(site.settings.postgres.database)) as conn:
        t0 = time.monotonic()
        conn.execute(
            f"COPY events (rig, event_id, type, source, sequence, time, store_pos, data) FROM '{path}'"
        )  # server-side: the file the server reads itself
        conn.commit()
        copy = time.monotonic() - t0
    return ours, copy


def drain(site, toxi: Toxiproxy, tmp: Path, cap_kbs: int, images: int, events: int) -> dict:
    """A backlog of images and of events through a toxiproxy bandwidth cap, by the uplink's own shell."""
    bundle = site.add_rig("benchdrain")
    pg = toxi.proxy("bench-pg", site.pg.port)
    s3 = toxi.proxy("bench-s3", site.weed.ports["s3_https"])
    # toxiproxy's bandwidth toxic caps each connection (rate in kB/s, 1000 bytes): the events link is one
    # connection; the images link is upload_concurrency of them, each given its share of the link's cap,
    # so the link as a whole is held to the cap and a connection left idle shows as drain lost
    workers = UplinkSettings().upload_concurrency
    pg.toxic("bandwidth", "bandwidth", stream="upstream", rate=cap_kbs)
    s3.toxic("bandwidth", "bandwidth", stream="upstream", rate=cap_kbs // workers)
    # a site in service has its bucket's volumes: a fresh SeaweedFS grows them on the first write to the
    # bucket (2-3 s of the first PUTs here), a start-up cost that is not the drain's
    admin = site.weed.admin_client()
    for i in range(workers):
        admin.put_object(Bucket=site.settings.seaweedfs.bucket, Key=f"bench-warm/{i}", Body=bytes(1000))
    store = RigStore(tmp / "drain-rig", rig="benchdrain")
    rnd = random.Random(1)
    size = 500_000  # a lossy JPEG XL of the rig's 5 MP frame, about (lossless Mono8: 1-2 MB)
    for i in range(images):
        store.image(i, thumb=False, content=None)
        d = store.data / "cam0"
        body = rnd.randbytes(size)  # incompressible, like JPEG XL
        name = f"{1765593940000 + i}"
        (d / f"{name}.jxl").write_bytes(body)
        sha = hashlib.sha256(body).hexdigest()
        with store.store.transaction() as conn:
            conn.execute("UPDATE files SET sha256 = ?, bytes = ? WHERE path = ?", (sha, size, f"cam0/{name}.jxl"))
    image_bytes = sum(f.stat().st_size for f in store.data.rglob("*") if f.is_file())
    settings = UplinkSettings(
        site="bench", ca_file=str(bundle.file("ca.crt")), state_path=str(tmp / "drain-uplink.sqlite"),
        postgres=PostgresLink(host="localhost", port=pg.listen, database=site.settings.postgres.database,
                              password_file=str(bundle.file("postgres.password"))),
        s3=S3Link(endpoint=f"https://localhost:{s3.listen}", bucket=site.settings.seaweedfs.bucket,
                  access_key_file=str(bundle.file("s3.access_key")),
                  secret_key_file=str(bundle.file("s3.secret_key"))),
    )  # fmt: skip
    up = Uplink(service_config("uplink", settings, rig="benchdrain"), bus=FakeBus(FakeBroker(), "benchdrain", "uplink"),
                threaded=False, store_path=str(store.db), output_dir=str(store.data))  # fmt: skip
    up.start()
    try:
        t0 = time.monotonic()
        while up.step_images():
            pass
        images_s = time.monotonic() - t0
        sent = up.shipped["bytes"]
        store.telemetry(events)
        b0, t0 = up.shipped["bytes"], time.monotonic()
        while up.step_events():
            pass
        events_s = time.monotonic() - t0
        event_bytes = up.shipped["bytes"] - b0
    finally:
        up.stop()
    cap = cap_kbs * 1000
    image_cap = cap_kbs // workers * workers * 1000
    return {"cap_bytes_s": cap, "image_bytes": sent, "images_s": round(images_s, 2),
            "images_ratio": round(sent / images_s / image_cap, 3), "event_bytes": event_bytes, "events_s": round(events_s, 2),
            "events_ratio": round(event_bytes / events_s / cap, 3), "on_disk": image_bytes}  # fmt: skip


def live(site, tmp: Path, n: int) -> dict:
    """A CamEvent on the rig's broker -> the central broker through the bridge, healthy loopback link."""
    bundle = site.add_rig("benchlive")
    block = render_bridge("benchlive", "localhost", site.broker.tls_port, "", bundle.read("bridge.password"),
                          str(bundle.file("ca.crt")))  # fmt: skip
    rig_broker = Broker(tmp / "live-mq", conf_edit=lambda conf: conf + "\n" + block).start()
    arrived: dict[str, float] = {}
    ready = threading.Event()
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=SITE_VIEWER, protocol=mqtt.MQTTv5)
    c.username_pw_set(SITE_VIEWER, site.broker.users()[SITE_VIEWER])
    c.tls_set(ca_certs=str(site.settings.path("tls", "ca.crt")), cert_reqs=ssl.CERT_REQUIRED)
    c.on_message = lambda cl, u, m: arrived.setdefault(json.loads(m.payload)["id"], time.monotonic())
    c.on_connect = lambda cl, u, f, rc, p: cl.subscribe("fgc/benchlive/image/+/stored", qos=1)
    c.on_subscribe = lambda *a: ready.set()
    c.connect("localhost", site.broker.tls_port)
    c.loop_start()
    ready.wait(10)
    probe = Probe(rig_broker.host, rig_broker.port, client_id="fgc-bench-live")
    data = {"capture_id": "c", "label": "cam0", "path": "cam0/1.jxl", "unix_ms": 1, "yaw_deg": 0.0, "pitch_deg": 0.0,
            "width": 1, "height": 1, "bytes": 1, "encode_ms": 1.0}  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not arrived and time.monotonic() < deadline:  # the bridge connects in the background
            probe.send("fgc/benchlive/image/cam0/stored", "fgc.image.stored.v1", data, rig="benchlive")
            time.sleep(0.5)
        arrived.clear()
        sent: dict[str, float] = {}
        for _ in range(n):
            env = make_envelope("fgc/benchlive/encoder_worker", "fgc.image.stored.v1", data, 1)
            sent[env["id"]] = time.monotonic()
            probe.publish_nowait("fgc/benchlive/image/cam0/stored", json.dumps(env))
            time.sleep(0.02)
        deadline = time.monotonic() + 20
        while len(set(sent) & set(arrived)) < n and time.monotonic() < deadline:
            time.sleep(0.1)
        lat = [(arrived[i] - t) * 1000 for i, t in sent.items() if i in arrived]
        return {"latency": summary(lat), "lost": n - len(lat)}
    finally:
        probe.close()
        c.loop_stop()
        c.disconnect()
        rig_broker.stop()


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=4)
    args = ap.parse_args()
    rep = Report("fleet")
    with site_running() as site:
        root = site.settings.root
        toxi = Toxiproxy(root / "toxiproxy")
        try:
            g = ingest(site, args.rigs, scaled(25_000, args.scale, 2000), root)
            print(f"ingest: {g}", flush=True)
            rep.add("fleet.ingest.ratio", f"central ingest, {args.rigs} rigs at once, vs PostgreSQL's COPY",
                    g["ours_eps"], "events/s", limit=f"COPY {g['copy_eps']} events/s", ratio=round(g["ours_eps"] /
                    g["copy_eps"], 3), goal=">= 0.8", met=g["ours_eps"] >= 0.8 * g["copy_eps"])  # fmt: skip
            d = drain(
                # 60 images: 2 minutes of one camera at 2 s a capture, the backlog of a short outage (each
                # connection ends on its last image alone: with 15 that tail was a tenth of the drain)
                site,
                toxi,
                root,
                cap_kbs=1024,
                images=scaled(60, args.scale, 8),
                events=scaled(20_000, args.scale, 3000),
            )
            print(f"drain: {d}", flush=True)
            for what in ("images", "events"):
                ratio = d[f"{what}_ratio"]
                rep.add(f"fleet.drain.{what}", f"drain of {what} after an outage vs the link's cap", round(ratio * d["cap_bytes_s"]),
                        "B/s", limit=f"toxiproxy cap {d['cap_bytes_s']} B/s", ratio=ratio, goal=">= 0.9", met=ratio >= 0.9)  # fmt: skip
            lv = live(site, root, scaled(200, args.scale, 50))
            print(f"live: {lv}", flush=True)
            rep.add("fleet.live.p99", "live CamEvent rig -> central broker (bridge, TLS) p99", lv["latency"]["p99"], "ms",
                    note=f"p50 {lv['latency']['p50']:.1f} ms, n={lv['latency']['n']}, lost {lv['lost']}")  # fmt: skip
            rep.detail("ingest", g)
            rep.detail("drain", d)
            rep.detail("live", lv)
        finally:
            toxi.stop()
    rep.write(args.json)


if __name__ == "__main__":
    main()
