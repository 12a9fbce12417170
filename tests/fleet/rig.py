"""A simulated rig of the fleet (the fault scenarios' full rig plus its uplink, every link through
toxiproxy) and the fleet's ledger: the rig's store and files against what the site holds, by id and sha256."""

from __future__ import annotations

import hashlib
import sqlite3
import sys
from dataclasses import dataclass, field
from pathlib import Path

import psycopg

from encoder_worker.service import service_name
from fgc_common import access
from fgc_common.site_registry import render_bridge
from fgc_site.site import Site
from tests.faults.rig import FaultRig
from tests.harness.wait import wait_until

from .toxiproxy import Proxy, Toxiproxy

PY = sys.executable


class FleetRig(FaultRig):
    """One rig: broker, motor-sim, gateway, scheduler, camera-service, encoder, recorder and the uplink,
    whose PostgreSQL and S3 links go through toxiproxy (proxies `<rig>-pg`, `<rig>-s3`)."""

    def __init__(self, workdir: Path, cams, site: Site, toxi: Toxiproxy, rig: str, uplink: dict | None = None,
                 *, bridge: bool = False, **kw):  # fmt: skip
        """bridge: the rig's Mosquitto bridged to the central broker too, through toxiproxy (`<rig>-mqtt`)."""
        self.site = site
        self.bundle = site.add_rig(rig)
        self.pg_proxy: Proxy = toxi.proxy(f"{rig}-pg", site.pg.port)
        self.s3_proxy: Proxy = toxi.proxy(f"{rig}-s3", site.weed.ports["s3_https"])
        self.mqtt_proxy: Proxy | None = None
        b = self.bundle
        if bridge:
            self.mqtt_proxy = toxi.proxy(f"{rig}-mqtt", site.broker.tls_port)
            kw["broker_conf"] = render_bridge(rig, "localhost", self.mqtt_proxy.listen, "", b.read("bridge.password"),
                                              str(b.file("ca.crt")))  # fmt: skip
        table = {
            "site": site.settings.name,
            "ca_file": str(b.file("ca.crt")),
            "state_path": str(Path(workdir) / "run" / "uplink.sqlite"),
            "poll_s": 0.3,
            "status_s": 1.0,
            "retry_initial_s": 0.3,
            "retry_max_s": 2.0,
            "postgres": {
                "host": "localhost",
                "port": self.pg_proxy.listen,
                "database": site.settings.postgres.database,
                "password_file": str(b.file("postgres.password")),
                "connect_timeout_s": 5,
                "statement_timeout_s": 30,
            },
            "s3": {
                "endpoint": f"https://localhost:{self.s3_proxy.listen}",
                "bucket": site.settings.seaweedfs.bucket,
                "access_key_file": str(b.file("s3.access_key")),
                "secret_key_file": str(b.file("s3.secret_key")),
                "timeout_s": 10.0,
            },
            **(uplink or {}),
        }
        # each rig's encoder-worker is its own instance: they share the test process's credentials dir
        instance = f"fleet_{rig}"
        kw.setdefault("encoder_worker", {"instance": instance})
        super().__init__(workdir, cams, rig={"name": rig}, uplink=table, **kw)
        # its broker user is the worker's bus name (lowercased: encoder_worker_fleet_riga for rigA)
        self.broker.users[service_name(instance)] = access.ROLES["encoder_worker"]

    def start(self, *, scheduler: bool = True) -> FleetRig:
        super().start(scheduler=scheduler)
        self.start_uplink()
        return self

    def start_uplink(self) -> None:
        assert self.stack is not None and self.config is not None
        self.stack.start("uplink", command=[PY, "-m", "uplink", "--config", str(self.config)])

    def link(self, up: bool) -> None:
        """Both of the uplink's links (and the bridge, when there is one) down (toxiproxy refuses and cuts
        them) or back."""
        self.pg_proxy.enable(up)
        self.s3_proxy.enable(up)
        if self.mqtt_proxy is not None:
            self.mqtt_proxy.enable(up)


@dataclass
class FleetRow:
    scenario: str
    rig: str
    events_rig: int = 0
    events_site: int = 0
    images_rig: int = 0
    images_site: int = 0
    lost: int = 0
    doubled: int = 0
    drain_s: float | None = None
    note: str = ""
    details: list[str] = field(default_factory=list)


def rig_snapshot(r: FleetRig) -> tuple[dict[str, int], list[tuple[str, str, str | None, str]]]:
    """(event id -> store pos, [(stored_event_id, path, CamEvent sha256, thumbnail_path)]) of the rig now."""
    conn = sqlite3.connect(f"file:{r.run / 'events.sqlite'}?mode=ro", uri=True, timeout=10)
    try:
        ids = dict(conn.execute("SELECT id, pos FROM events").fetchall())
        files = conn.execute(
            "SELECT f.event_id, f.path, f.sha256, coalesce(json_extract(e.payload, '$.data.thumbnail_path'), '') "
            "FROM files f JOIN events e ON e.id = f.event_id WHERE f.state = 'present'"
        ).fetchall()
    finally:
        conn.close()
    return ids, files


def site_snapshot(site: Site, rig: str) -> tuple[dict[str, int], dict[str, str], int]:
    """(event id -> copies, object key -> sha256 confirmed, uploaded events per key beyond the first)."""
    with psycopg.connect(site.pg.owner_dsn()) as conn:
        ids = dict(conn.execute("SELECT event_id, count(*) FROM events WHERE rig = %s GROUP BY 1", (rig,)).fetchall())
        objects = dict(conn.execute("SELECT key, sha256 FROM objects WHERE rig = %s", (rig,)).fetchall())
        extra = conn.execute(
            "SELECT coalesce(sum(n - 1), 0) FROM (SELECT count(*) AS n FROM events WHERE rig = %s "
            "AND type = 'fgc.uplink.uploaded.v1' GROUP BY data->>'key') AS k",
            (rig,),
        ).fetchone()[0]
    return ids, objects, int(extra)


def expected_objects(r: FleetRig, files) -> dict[str, tuple[str, Path]]:
    """key -> (sha256 the site must hold, the local file) for every catalogued image's objects."""
    out = {}
    for _sid, rel, sha, thumb in files:
        label, name = rel.split("/", 1)
        stem = name.removesuffix(".jxl")
        parts = [(".jxl", sha)] + [(".json", None)] + ([(".thumb.jpg", None)] if thumb else [])
        for suffix, want in parts:
            local = r.data / label / f"{stem}{suffix}"
            digest = want or (hashlib.sha256(local.read_bytes()).hexdigest() if local.exists() else "missing")
            out[f"{r.rig}/{label}/{stem}{suffix}"] = (digest, local)
    return out


def tally(scenario: str, r: FleetRig, upto: dict[str, int] | None = None, note: str = "") -> FleetRow:
    """The rig's events (those in `upto`, a snapshot taken after the rig was drained) and objects
    against the site's: lost = on the rig, not at the site (or another sha256); doubled = a copy more."""
    ids, files = rig_snapshot(r)
    ids = upto if upto is not None else ids
    site_ids, objects, extra_uploads = site_snapshot(r.site, r.rig)
    want = expected_objects(r, files)
    row = FleetRow(scenario, r.rig, note=note)
    row.events_rig, row.events_site = len(ids), sum(1 for i in ids if i in site_ids)
    row.images_rig = len(want)
    row.images_site = sum(1 for k, (sha, _) in want.items() if objects.get(k) == sha)
    for i in sorted(set(ids) - set(site_ids)):
        row.lost += 1
        row.details.append(f"event {i} (pos {ids[i]}) not at the site")
    for k, (sha, _) in sorted(want.items()):
        if objects.get(k) != sha:
            row.lost += 1
            row.details.append(f"object {k}: site {objects.get(k)!r} rig {sha!r}")
    foreign = set(site_ids) - set(ids) - set(rig_snapshot(r)[0])
    for i in sorted(foreign):
        row.lost += 1  # at the site, never in the rig's store: not this rig's
        row.details.append(f"event {i} at the site but not on the rig")
    copies = sum(n - 1 for n in site_ids.values() if n > 1)
    row.doubled = copies + extra_uploads
    if copies or extra_uploads:
        row.details.append(f"{copies} events twice at the site, {extra_uploads} objects confirmed twice")
    return row


def wait_shipped(r: FleetRig, upto: dict[str, int], timeout: float) -> None:
    """Until the site holds every event of `upto` and every object of the rig's catalogued images."""

    def done() -> bool:
        row = tally("wait", r, upto)
        return row.lost == 0

    try:
        wait_until(done, timeout, f"{r.rig}: the site to hold everything", interval=1.0)
    except AssertionError:
        pass  # the caller's tally says what is missing


def format_table(rows: list[FleetRow]) -> str:
    head = ["scenario", "rig", "events rig/site", "objects rig/site (sha256)", "lost", "doubled", "drain s", "note"]
    cells = [
        [r.scenario, r.rig, f"{r.events_rig}/{r.events_site}", f"{r.images_rig}/{r.images_site}", str(r.lost),
         str(r.doubled), "-" if r.drain_s is None else f"{r.drain_s:.1f}", r.note]
        for r in rows
    ]  # fmt: skip
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def power_cycle(r: FleetRig) -> None:
    """Every process of the rig SIGKILLed at once (broker too), then the rig boots again as it would."""
    assert r.stack is not None
    for name in list(r.stack.procs):
        r.stack.kill(name)
    r.broker.kill()
    r.broker.start()  # same port, same persistence directory
    r.start_service("recorder")
    for name in ("encoder_worker", "camera_service", "motor_sim", "motor_gateway", "scheduler"):
        r.start_service(name)
    r.start_uplink()


def objects_readable(r: FleetRig) -> list[str]:
    """Every object the site confirmed for this rig, read back from the S3 store and hashed: the problems."""
    import hashlib as _h

    _ids, objects, _ = site_snapshot(r.site, r.rig)
    client = r.site.weed.admin_client()
    bad = []
    for key, sha in sorted(objects.items()):
        try:
            body = client.get_object(Bucket=r.site.settings.seaweedfs.bucket, Key=key)["Body"].read()
        except Exception as exc:
            bad.append(f"{key}: {type(exc).__name__}: {exc}")
            continue
        if _h.sha256(body).hexdigest() != sha:
            bad.append(f"{key}: sha256 differs")
    return bad
