"""The full simulated rig for the fault scenarios, and the ledger that says whether anything was lost or doubled.

Real processes on loopback: Mosquitto on a free port (persistence on), motor-sim over a pty (or TCP),
motor-gateway, scheduler, Aravis fake cameras at FGC_TEST_NET addresses, the built C++
camera-service, encoder-worker and recorder. The ledger joins what the rig says from every side:
triggers (store and probe), the sidecars and .jxl files on disk, the catalog, retention's deletions,
and the errors the services reported for a frame they could not deliver.
"""

from __future__ import annotations

import collections
import json
import os
import re
import sqlite3
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fgc_common import access
from tests.camera_service.conftest import BINARY, camera_entry
from tests.harness.broker import Broker
from tests.harness.bus_probe import Probe
from tests.harness.rigconfig import SIM_CONFIG, deep_merge, dump_toml
from tests.harness.stack import Stack
from tests.harness.wait import wait_until

FULL = os.environ.get("FGC_FAULTS", "") == "full"
RIG = "rig1"
FIRST_ADDR = 61  # 127.0.<FGC_TEST_NET>.61..64: apart from the other tests' cameras
W, H = 320, 240
COMMAND_TYPES = {"fgc.motor.telemetry.v1"}  # QoS 0 by design: not counted as durable events


@dataclass(frozen=True)
class Size:
    cameras: int
    warmup: int  # complete captures before the fault
    after: int  # complete captures after recovery
    outage_s: float  # how long a thing stays dead
    camera_gone_s: float


SIZE = Size(4, 6, 6, 10.0, 30.0) if FULL else Size(2, 3, 3, 4.0, 15.0)


@dataclass
class Row:
    scenario: str
    triggered: int = 0
    jxl: int = 0
    catalog: int = 0
    published: int = 0
    stored: int = 0
    lost: int = 0
    doubled: int = 0
    recover_s: float | None = None
    reported: int = 0  # frames a service reported it could not deliver (accounted, not lost)
    note: str = ""
    details: list[str] = field(default_factory=list)


class FaultRig:
    def __init__(
        self,
        workdir: Path,
        cams,
        *,
        broker_conf: str = "",
        proxied: tuple[set[str], int] | None = None,
        **tables: Any,
    ):
        self.workdir = Path(workdir)
        self.cams = cams
        self.run = self.workdir / "run"
        self.data = self.workdir / "data"
        self.run.mkdir(parents=True, exist_ok=True)
        self.data.mkdir(parents=True, exist_ok=True)
        edit = (lambda conf: conf + "\n" + broker_conf + "\n") if broker_conf else None
        self.broker = Broker(self.workdir / "mosquitto", conf_edit=edit)
        self.entries = [camera_entry(f"cam{i}", c.host, "Mono8", W, H) for i, c in enumerate(cams)]
        self.labels = [e["label"] for e in self.entries]
        self.tables = tables
        self.env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.env.pop("FGC_CONFIG", None)
        self.stack: Stack | None = None
        self.probe: Probe | None = None
        self.config: Path | None = None
        # services that reach the broker through another port (a NetProxy), by the env override
        self.proxied, self.proxy_port = proxied if proxied else (set(), 0)
        self.side: Stack | None = None

    # ---- configuration -----------------------------------------------------------------------
    def write_config(self) -> Path:
        with open(SIM_CONFIG, "rb") as f:
            cfg = tomllib.load(f)
        base = {
            "broker": {**self.broker.client_config(), "keepalive_s": 5},
            "motor_sim": {"pty_link": str(self.run / "motor-sim.pty")},
            "motor_gateway": {"port": str(self.run / "motor-sim.pty"), "reconnect_s": 0.5, "silence_timeout_s": 2.0},
            "camera_service": {
                "spool_dir": str(self.run / "spool"),
                "schema_dir": str(Path(SIM_CONFIG).parents[1] / "schemas"),
                "cameras": self.entries,
            },
            "scheduler": {
                "interval_s": 0.3,
                "settle_ms": 100,
                "restore_wait_s": 0.5,
                "trigger_timeout_s": 6.0,
                "move_timeout_s": 10.0,
                "grid": {"yaw_deg": [-10.0, 0.0, 10.0], "pitch_deg": [0.0]},
            },
            "encoder_worker": {
                "spool_dir": str(self.run / "spool"),
                "output_dir": str(self.data),
                "instance": "faults",
                "effort": 1,
                "publish_timeout_s": 3.0,
                "rescan_s": 1.0,
                "orphan_age_s": 1.0,
                "retry_initial_s": 0.5,
                "retry_max_s": 2.0,
            },
            "recorder": {
                "db_path": str(self.run / "events.sqlite"),
                "output_dir": str(self.data),
                "gap_grace_ms": 1000,
                "reconcile_s": 2.0,
                "retention": {"check_s": 1.0},
            },
        }
        cfg = deep_merge(deep_merge(cfg, base), self.tables)
        path = self.workdir / "rig.toml"
        path.write_text(dump_toml(cfg))
        self.config = path
        return path

    # ---- life ----------------------------------------------------------------------------------
    def start(self, *, scheduler: bool = True) -> FaultRig:
        if not BINARY.exists():
            raise RuntimeError(f"{BINARY} not built (make build)")
        self.broker.start()
        # each service logs in as its own user; the encoder-worker instance "faults" is one more
        self.broker.ensure_users({"encoder_worker_faults": access.ROLES["encoder_worker"]})
        self.write_config()
        self.stack = Stack(self.config, self.workdir / "logs", self.env)
        if self.proxied:
            self.side = Stack(self.config, self.workdir / "logs", dict(self.env, FGC_BROKER__PORT=str(self.proxy_port)))
        self.probe = Probe(self.broker.host, self.broker.port, client_id=f"fgc-faults-probe-{os.getpid()}")
        self.start_service("recorder")
        self.wait_online("recorder")
        for name in ("encoder_worker", "camera_service", "motor_sim", "motor_gateway"):
            self.start_service(name)
        for label in self.labels:
            self.probe.wait_for(
                lambda _: any(m.data.get("online") for m in self.probe.on_topic(f"fgc/{RIG}/camera/{label}/status")),
                timeout=40,
                what=f"{label} online",
            )
        if scheduler:
            self.start_service("scheduler")
        return self

    def start_service(self, name: str) -> None:
        (self.side if name in self.proxied and self.side is not None else self.stack).start(name)

    def wait_online(self, service: str, after: float = 0.0, timeout: float = 30.0) -> None:
        topic = f"fgc/{RIG}/{service}/status"
        self.probe.wait_for(
            lambda _: any(m.at >= after and m.data["state"] == "online" for m in self.probe.on_topic(topic)),
            timeout=timeout,
            what=f"{service} online",
        )

    def stop(self) -> None:
        for st in (self.stack, self.side):
            if st is not None:
                st.stop_all()
        if self.probe is not None:
            self.probe.close()
        self.broker.stop()

    # ---- progress ------------------------------------------------------------------------------
    def db(self) -> sqlite3.Connection:
        return sqlite3.connect(f"file:{self.run / 'events.sqlite'}?mode=ro", uri=True, timeout=10)

    def complete_in_catalog(self, since_ms: int = 0) -> set[str]:
        """Capture ids triggered at or after since_ms with a CamEvent of every camera in the catalog."""
        try:
            conn = self.db()
        except sqlite3.Error:
            return set()
        try:
            rows = conn.execute(
                "SELECT capture_id, payload FROM events WHERE type IN ('fgc.camera.trigger.v1', 'fgc.image.stored.v1')"
            ).fetchall()
        except sqlite3.Error:
            return set()
        finally:
            conn.close()
        trig, stored = {}, collections.defaultdict(set)
        for cid, payload in rows:
            d = json.loads(payload)
            if d["type"] == "fgc.camera.trigger.v1":
                trig[cid] = d["data"]["unix_ms"]
            else:
                stored[cid].add(d["data"]["label"])
        return {c for c, t in trig.items() if t >= since_ms and stored.get(c, set()) >= set(self.labels)}

    def wait_captures(self, n: int, since_ms: int = 0, timeout: float = 120.0) -> float:
        """Wait for n complete captures triggered after since_ms; returns the seconds it took."""
        t0 = time.monotonic()
        wait_until(
            lambda: len(self.complete_in_catalog(since_ms)) >= n,
            timeout,
            f"{n} complete captures after {since_ms} (logs in {self.workdir})",
            interval=0.3,
        )
        return time.monotonic() - t0

    def drain(self, timeout: float = 90.0) -> None:
        """Stop new captures, then wait until every frame is encoded and every sidecar catalogued."""
        for st in (self.stack, self.side):
            if st is not None:
                st.stop("scheduler")
        time.sleep(2.0)  # under test: the tally's definition, frames of the last trigger get 2 s to arrive
        try:
            wait_until(
                lambda: not list((self.run / "spool").glob("*.frame")) and self._uncatalogued_sidecars() == 0,
                timeout,
                "an empty spool and every sidecar catalogued",
                interval=0.5,
            )
        except AssertionError:
            pass  # the tally then counts what is missing, which is the finding
        time.sleep(3.0)  # under test: the tally's definition, the last statuses and errors get 3 s to reach the store

    def _uncatalogued_sidecars(self) -> int:
        ids = self._stored_ids()
        return sum(1 for env in self._sidecars() if env.get("id") not in ids)

    def _sidecars(self) -> list[dict]:
        out = []
        for p in self.data.glob("*/*.json"):
            try:
                out.append(json.loads(p.read_bytes()))
            except (OSError, ValueError):
                pass
        return out

    def _stored_ids(self) -> set[str]:
        try:
            conn = self.db()
            try:
                return {r[0] for r in conn.execute("SELECT id FROM events")}
            finally:
                conn.close()
        except sqlite3.Error:
            return set()

    # ---- the ledger ----------------------------------------------------------------------------
    def tally(self, scenario: str, recover_s: float | None, note: str = "") -> Row:
        conn = self.db()
        rows = conn.execute("SELECT id, type, payload FROM events").fetchall()
        dup_ids = conn.execute("SELECT count(*) - count(DISTINCT id) FROM events").fetchone()[0]
        conn.close()
        stored_ids = {r[0] for r in rows}
        envs = [json.loads(p) for _, _, p in rows]
        for m in list(self.probe.messages):  # what the broker delivered to an independent client
            try:
                envs.append(m.json)
            except ValueError:
                pass
        # the frames each capture expects: the cameras its trigger names (those the scheduler knew online)
        triggers = {
            e["data"]["capture_id"]: e["data"].get("labels") or self.labels
            for e in envs
            if e.get("type") == "fgc.camera.trigger.v1"
        }
        catalog = collections.defaultdict(set)  # (cid, label) -> CamEvent ids in the store
        for _, t, p in rows:
            if t == "fgc.image.stored.v1":
                d = json.loads(p)["data"]
                catalog[(d["capture_id"], d["label"])].add(json.loads(p)["id"])
        on_disk = collections.defaultdict(list)
        sidecar_ids = set()
        for env in self._sidecars():
            d = env.get("data", {})
            on_disk[(d.get("capture_id"), d.get("label"))].append(d.get("path"))
            sidecar_ids.add(env.get("id"))
        deleted = {
            (e["data"]["capture_id"], e["data"]["label"]) for e in envs if e.get("type") == "fgc.retention.deleted.v1"
        }
        reported = self._reported(envs)
        r = Row(scenario, note=note, recover_s=recover_s)
        r.triggered = len(triggers)
        r.jxl = len(list(self.data.glob("*/*.jxl"))) + len(deleted)
        r.catalog = sum(len(v) for v in catalog.values())
        durable = {e["id"] for e in envs if e.get("type") not in COMMAND_TYPES}
        probe_ids = {m.json["id"] for m in list(self.probe.messages) if m.type and m.type not in COMMAND_TYPES}
        r.published, r.stored = len(probe_ids), len(probe_ids & stored_ids)
        for cid in sorted(triggers):
            for label in triggers[cid]:
                key = (cid, label)
                have = bool(catalog.get(key)) and (bool(on_disk.get(key)) or key in deleted)
                if have:
                    continue
                if key in reported:
                    r.reported += 1
                    continue
                r.lost += 1
                r.details.append(f"lost {cid}/{label}: catalog={bool(catalog.get(key))} disk={bool(on_disk.get(key))}")
        camevents_seen = {e["id"] for e in envs if e.get("type") == "fgc.image.stored.v1"}
        for eid in sorted((camevents_seen | sidecar_ids) - stored_ids):
            r.lost += 1
            r.details.append(f"CamEvent {eid} not in the store")
        for key, paths in on_disk.items():
            if len(paths) > 1:
                r.doubled += len(paths) - 1
                r.details.append(f"doubled files {key}: {paths}")
        for key, ids in catalog.items():
            if len(ids) > 1:
                r.doubled += len(ids) - 1
                r.details.append(f"doubled CamEvents {key}: {sorted(ids)}")
        r.doubled += dup_ids
        del durable
        return r

    def _reported(self, envs: list[dict]) -> set[tuple[str, str]]:
        """(capture id, label) of every frame a service said it could not deliver."""
        out = set()
        for e in envs:
            if e.get("type") != "fgc.error.v1":
                continue
            d = e["data"]
            cid = d.get("capture_id")
            if not cid:
                continue
            msg = d.get("message", "")
            if d["service"] == "camera_service":
                label = msg.split(":", 1)[0]
                out |= {(cid, lb) for lb in self.labels if lb == label} or {(cid, lb) for lb in self.labels}
            elif d["code"] == "scheduler.trigger_timeout":
                m = re.search(r"no frame from (.*?) within", msg)
                out |= {(cid, lb.strip()) for lb in (m.group(1).split(",") if m else [])}
            elif d["code"] == "scheduler.camera_lost":
                m = re.search(r"camera (\S+) went offline", msg)
                if m:
                    out.add((cid, m.group(1)))
        return out


def format_table(rows: list[Row]) -> str:
    head = ["scenario", "triggered", ".jxl", "catalog", "events pub/stored", "lost", "doubled", "recover s", "note"]
    cells = [
        [
            r.scenario,
            str(r.triggered),
            str(r.jxl),
            str(r.catalog),
            f"{r.published}/{r.stored}",
            str(r.lost),
            str(r.doubled),
            "-" if r.recover_s is None else f"{r.recover_s:.1f}",
            (r.note + (f"; {r.reported} frames reported lost by a service" if r.reported else "")).strip("; "),
        ]
        for r in rows
    ]
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)
