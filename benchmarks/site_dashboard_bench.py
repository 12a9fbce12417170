"""Benchmark (figures, not pass/fail): the site dashboard's fleet page with 200 rigs' worth of events in the
site's PostgreSQL (a real site: PostgreSQL 15, SeaweedFS, the central Mosquitto).

Each rig gets, over the last two hours: a capture every 10 s with two images (their thumbnails confirmed
in `objects`, but for the newest two captures'), an uplink state every 10 s, some errors, and telemetry
(the bulk of its events). The site dashboard runs in this process; the figure
is the server time of GET / (the fleet page, its PostgreSQL query for every rig and the render) and of
GET /api/fleet, p99 over repeated requests. Target: p99 <= 1 s.

    .venv/bin/python benchmarks/site_dashboard_bench.py [--scale 0.3] [--rigs 200]
"""

from __future__ import annotations

import json
import time
from datetime import UTC, datetime, timedelta

import _rig  # noqa: F401  (puts the repository on sys.path: tests.*)
import httpx
import psycopg
from _report import Report, scaled, suite_args
from _rig import site_running
from _stats import summary

from fgc_common.clock import unix_ms
from fgc_common.envelope import make_envelope
from site_dashboard.config import SiteDashboardSettings
from site_dashboard.service import SiteDashboard
from tests.harness.broker import free_port

SPAN_S = 2 * 3600
CAPTURE_EVERY_S = 10
TELEMETRY_PER_CAPTURE = 10
ERRORS = 12


def _copy(conn: psycopg.Connection, table: str, cols: tuple[str, ...], rows: list[tuple]) -> None:
    with conn.cursor().copy(f"COPY {table} ({', '.join(cols)}) FROM STDIN") as cp:
        for r in rows:
            cp.write_row(r)


def load(site, n_rigs: int, captures: int) -> dict:
    """n_rigs rigs' rows straight into the tables (as the owner, as fgc_ingest_staging would leave them)."""
    now = datetime.now(UTC)
    t0 = time.monotonic()
    events = 0
    ev_cols = ("rig", "event_id", "type", "source", "sequence", "time", "store_pos", "data")
    with psycopg.connect(site.pg.owner_dsn()) as conn:
        for r in range(n_rigs):
            rig = f"bench{r:03d}"
            conn.execute("INSERT INTO rigs (rig, role) VALUES (%s, %s) ON CONFLICT DO NOTHING", (rig, f"rig_{rig}"))
            ev, caps, imgs, objs, pos = [], [], [], [], 0
            for i in range(captures):
                t = now - timedelta(seconds=SPAN_S) + timedelta(seconds=i * SPAN_S / captures)
                ms = int(t.timestamp() * 1000)
                cid = f"{rig}-c{i}"
                grid = i % 9
                yaw, pitch = (grid % 3 - 1) * 10.0, (grid // 3) * 10.0
                caps.append((rig, cid, f"{cid}-t", t, ms, yaw, pitch, grid, json.dumps(["cam0", "cam1"])))
                pos += 1
                ev.append((rig, f"{cid}-t", "fgc.camera.trigger.v1", f"fgc/{rig}/scheduler", pos, t, pos,
                           json.dumps({"capture_id": cid, "unix_ms": ms, "yaw_deg": yaw, "pitch_deg": pitch,
                                       "grid_index": grid})))  # fmt: skip
                for lb in ("cam0", "cam1"):
                    key = f"{rig}/{lb}/{ms}"
                    if i < captures - 2:  # the newest two captures' objects still on their way
                        objs.append(
                            (rig, f"{key}.thumb.jpg", f"{cid}-{lb}", "thumb", 2000, "0" * 64, f"{cid}-{lb}-up", t)
                        )
                    imgs.append((rig, f"{cid}-{lb}", cid, lb, ms, 20000, "0" * 64, 320, 240, yaw, pitch,
                                 f"{key}.jxl", f"{key}.thumb.jpg", f"{key}.json", t))  # fmt: skip
                    pos += 1
                    ev.append((rig, f"{cid}-{lb}", "fgc.image.stored.v1", f"fgc/{rig}/encoder_worker", pos, t, pos,
                               json.dumps({"capture_id": cid, "label": lb, "unix_ms": ms})))  # fmt: skip
                lag = {"events": i % 50, "telemetry": i % 500, "images": i % 5, "bytes": 1000, "oldest_unsent_s": 1.0}
                pos += 1
                ev.append((rig, f"{cid}-u", "fgc.uplink.state.v1", f"fgc/{rig}/uplink", pos, t, pos,
                           json.dumps({"lag": lag})))  # fmt: skip
                for k in range(TELEMETRY_PER_CAPTURE):
                    pos += 1
                    ev.append((rig, f"{cid}-m{k}", "fgc.motor.telemetry.v1", f"fgc/{rig}/motor_gateway", pos, t, pos,
                               '{"yaw": {"degrees": 0}}'))  # fmt: skip
            for k in range(ERRORS):
                pos += 1
                t = now - timedelta(seconds=k * 300)
                ev.append(
                    (
                        rig,
                        f"{rig}-e{k}",
                        "fgc.error.v1",
                        f"fgc/{rig}/scheduler",
                        pos,
                        t,
                        pos,
                        json.dumps({"code": "scheduler.trigger_timeout", "service": "scheduler", "message": "m"}),
                    )
                )
            _copy(conn, "events", ev_cols, ev)
            _copy(conn, "captures", ("rig", "capture_id", "trigger_event_id", "time", "unix_ms", "yaw_deg",
                                     "pitch_deg", "grid_index", "labels"), caps)  # fmt: skip
            _copy(conn, "images", ("rig", "stored_event_id", "capture_id", "label", "unix_ms", "bytes", "sha256",
                                   "width", "height", "yaw_deg", "pitch_deg", "key_jxl", "key_thumb", "key_sidecar",
                                   "time"), imgs)  # fmt: skip
            _copy(
                conn,
                "objects",
                ("rig", "key", "stored_event_id", "part", "bytes", "sha256", "uploaded_event_id", "time"),
                objs,
            )
            conn.execute("INSERT INTO uplink_progress (rig, lane, last_pos, events) VALUES (%s, 'events', %s, %s)",
                         (rig, pos, len(ev)))  # fmt: skip
            conn.commit()
            events += len(ev)
        conn.execute("ANALYZE")
    return {"rigs": n_rigs, "events": events, "load_s": round(time.monotonic() - t0, 1)}


def live(dash: SiteDashboard, n_rigs: int) -> None:
    """Each rig's scheduler and uplink state in the live model, as the central broker would bring them."""
    now = unix_ms()
    with dash.lock:
        for r in range(n_rigs):
            rig = f"bench{r:03d}"
            for topic, service, type_, data in (
                (f"fgc/{rig}/scheduler/state", "scheduler", "fgc.scheduler.state.v1", {"control_code": 0, "phase": "idle"}),
                (f"fgc/{rig}/uplink/state", "uplink", "fgc.uplink.state.v1",
                 {"links": {"postgres": "up", "s3": "up"}, "lag": {"events": 1, "images": 0}, "disk_free_bytes": 10**10}),
            ):  # fmt: skip
                dash.fleet.apply(topic, make_envelope(f"fgc/{rig}/{service}", type_, data, 1), False, now)


def timed(client: httpx.Client, path: str, n: int) -> dict:
    ms = []
    for _ in range(n):
        t = time.perf_counter()
        r = client.get(path)
        ms.append((time.perf_counter() - t) * 1000)
        r.raise_for_status()
    return summary(ms)


def main() -> None:
    ap = suite_args(__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=200)
    args = ap.parse_args()
    rep = Report("site_dashboard")
    with site_running() as site:
        dash = None
        try:
            loaded = load(site, args.rigs, scaled(SPAN_S / CAPTURE_EVERY_S, args.scale, 60))
            print(f"loaded: {loaded}", flush=True)
            dash = SiteDashboard(site.settings, SiteDashboardSettings(port=free_port()))
            dash.start()
            live(dash, args.rigs)
            n = scaled(60, args.scale, 20)
            with httpx.Client(base_url=f"http://127.0.0.1:{dash.port}", timeout=60) as c:
                body = c.get("/").text  # warm: the pool's connections, the templates
                assert body.count('<tr data-rig="bench') == args.rigs, "every rig on the page"
                page = timed(c, "/", n)
                api = timed(c, "/api/fleet", n)
            print(f"fleet page: {page}; /api/fleet: {api}", flush=True)
            rep.add("site_dashboard.fleet.p99", f"fleet page, {args.rigs} rigs ({loaded['events']} events at the site), "
                    "p99 server time", page["p99"], "ms", limit="1000 ms", ratio=round(page["p99"] / 1000, 3),
                    goal="<= 1000 ms", met=page["p99"] <= 1000, note=f"p50 {page['p50']} ms, n={page['n']}")  # fmt: skip
            rep.add("site_dashboard.api_fleet.p99", f"/api/fleet, {args.rigs} rigs, p99", api["p99"], "ms",
                    note=f"p50 {api['p50']} ms")  # fmt: skip
            rep.detail("load", loaded)
            rep.detail("page", page)
            rep.detail("api", api)
        finally:
            if dash is not None:
                dash.stop()
    rep.write(args.json)


if __name__ == "__main__":
    main()
