"""The site's PostgreSQL, read through a psycopg 3 pool as the dashboard's login role (a member of
fgc_reader: SELECT on every table, every rig's rows, nothing written). Each method is one or two
queries; the fleet's figures for every rig come from one query using the catalog's (rig, time) indexes."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import psycopg
from psycopg.rows import dict_row
from psycopg_pool import ConnectionPool, PoolTimeout

from dashboard.captures import CaptureFilters
from dashboard.store import AROUND_TYPES
from dashboard.trace import build_trace
from fgc_common.registry import EventType

from .fleet import RigStats

log = logging.getLogger("fgc.site_dashboard.store")
T = EventType
TRACE_WINDOW_S = 120  # the move that led to a trigger is at most this much before it (recorder.query.move_before)
AROUND_LIMIT = 20_000


class StoreUnavailable(Exception):
    """PostgreSQL cannot be reached or refused the query; the page says so (503), nothing crashes."""


@dataclass(frozen=True)
class PgEvent:
    """An event row as dashboard.trace reads one (its EventLike)."""

    id: str
    type: str
    source: str
    topic: str
    time: str
    time_ms: int
    pos: int
    data: dict[str, Any]


def _ms(t: datetime | None) -> int | None:
    return None if t is None else int(t.timestamp() * 1000)


def _dt(ms: float) -> datetime:
    return datetime.fromtimestamp(ms / 1000, UTC)


def _event(row: dict[str, Any]) -> PgEvent:
    t = row["time"]
    return PgEvent(
        row["event_id"],
        row["type"],
        row["source"],
        "",
        t.isoformat().replace("+00:00", "Z"),
        _ms(t) or 0,
        int(row["store_pos"]),
        row["data"] if isinstance(row["data"], dict) else {},
    )


FLEET_SQL = """
SELECT r.rig,
  (SELECT count(*) FROM captures c WHERE c.rig = r.rig AND c.time > now() - interval '1 hour') AS captures_per_hour,
  (SELECT count(*) FROM events e WHERE e.rig = r.rig AND e.type = %(error)s
     AND e.time > now() - interval '1 hour') AS open_errors,
  (SELECT coalesce(sum(p.events), 0) FROM uplink_progress p WHERE p.rig = r.rig) AS events,
  l.capture_id, l.unix_ms, l.label, th.capture_id AS thumb_capture_id, th.label AS thumb_label
FROM rigs r
LEFT JOIN LATERAL (SELECT i.capture_id, i.unix_ms, i.label FROM images i
                   WHERE i.rig = r.rig ORDER BY i.unix_ms DESC LIMIT 1) l ON true
-- the newest thumbnail the S3 store confirmed (a newer image's may still be on its way)
LEFT JOIN LATERAL (SELECT i.capture_id, i.label FROM images i JOIN objects o ON o.rig = i.rig AND o.key = i.key_thumb
                   WHERE i.rig = r.rig ORDER BY i.unix_ms DESC LIMIT 1) th ON true
ORDER BY r.rig
"""

HISTORY_SQL = {
    "captures": "SELECT date_bin(%(bucket)s, time, %(origin)s) AS b, count(*) AS n FROM captures "
    "WHERE rig = %(rig)s AND time >= %(since)s GROUP BY 1 ORDER BY 1",
    "errors": "SELECT date_bin(%(bucket)s, time, %(origin)s) AS b, count(*) AS n FROM events "
    "WHERE rig = %(rig)s AND type = 'fgc.error.v1' AND time >= %(since)s GROUP BY 1 ORDER BY 1",
    "gaps": "SELECT date_bin(%(bucket)s, time, %(origin)s) AS b, coalesce(sum((data->>'missing')::bigint), count(*)) "
    "AS n FROM events WHERE rig = %(rig)s AND type = 'fgc.recorder.gap.v1' AND time >= %(since)s GROUP BY 1 ORDER BY 1",
    "lag": "SELECT date_bin(%(bucket)s, time, %(origin)s) AS b, max((data->'lag'->>'events')::bigint) AS events, "
    "max((data->'lag'->>'images')::bigint) AS images, max((data->'lag'->>'oldest_unsent_s')::float8) AS oldest "
    "FROM events WHERE rig = %(rig)s AND type = 'fgc.uplink.state.v1' AND time >= %(since)s GROUP BY 1 ORDER BY 1",
}

YAW_CLOSE = "abs(mod(mod((c.yaw_deg - %(yaw)s)::numeric, 360) + 540, 360) - 180) <= %(tol)s"


class SiteStore:
    def __init__(self, dsn: str, max_size: int = 8):
        self.pool = ConnectionPool(
            dsn,
            min_size=1,
            max_size=max_size,
            open=False,
            timeout=5.0,
            kwargs={"row_factory": dict_row, "autocommit": True},
            name="site-dashboard",
        )

    def start(self) -> None:
        self.pool.open(wait=False)

    def stop(self) -> None:
        self.pool.close()

    def _rows(self, sql: str, args: dict[str, Any] | tuple[Any, ...] = ()) -> list[dict[str, Any]]:
        try:
            with self.pool.connection() as conn:
                return list(conn.execute(sql, args).fetchall())  # type: ignore[arg-type]
        except (psycopg.Error, PoolTimeout) as exc:
            raise StoreUnavailable(f"{type(exc).__name__}: {exc}".strip()[:300]) from None

    def readable(self) -> tuple[bool, str]:
        try:
            self._rows("SELECT 1")
            return True, "ok"
        except StoreUnavailable as exc:
            return False, str(exc)

    # ---- the fleet --------------------------------------------------------------------------------
    def fleet(self) -> dict[str, RigStats]:
        out = {}
        for r in self._rows(FLEET_SQL, {"error": str(T.ERROR)}):
            out[r["rig"]] = RigStats(
                captures_per_hour=int(r["captures_per_hour"]),
                open_errors=int(r["open_errors"]),
                last_capture_id=r["capture_id"],
                last_capture_ms=r["unix_ms"],
                last_label=r["label"],
                thumb_capture_id=r["thumb_capture_id"],
                thumb_label=r["thumb_label"],
                events=int(r["events"]),
            )
        return out

    def rigs(self) -> list[str]:
        return [r["rig"] for r in self._rows("SELECT rig FROM rigs ORDER BY rig")]

    def progress(self, rig: str) -> list[dict[str, Any]]:
        rows = self._rows(
            "SELECT lane, last_pos, events, updated_at FROM uplink_progress WHERE rig = %s ORDER BY lane", (rig,)
        )
        return [{**r, "updated_ms": _ms(r.pop("updated_at"))} for r in rows]

    def history(self, rig: str, span_s: int, buckets: int, now_ms: int) -> dict[str, Any]:
        """Per bucket over the last span_s: captures, errors, gap sizes, and the uplink's lag (its maximum)."""
        bucket_s = max(1, span_s // buckets)
        origin = _dt(now_ms - now_ms % (bucket_s * 1000))
        since = _dt(origin.timestamp() * 1000 - (buckets - 1) * bucket_s * 1000)
        args = {"bucket": f"{bucket_s} seconds", "origin": origin, "since": since, "rig": rig}
        out: dict[str, Any] = {"start_ms": _ms(since), "bucket_s": bucket_s, "buckets": buckets}
        for name, sql in HISTORY_SQL.items():
            rows = self._rows(sql, args)
            if name == "lag":
                out[name] = [
                    {
                        "i": self._index(r["b"], since, bucket_s),
                        "events": r["events"],
                        "images": r["images"],
                        "oldest_s": r["oldest"],
                    }
                    for r in rows
                ]
            else:
                series = [0] * buckets
                for r in rows:
                    i = self._index(r["b"], since, bucket_s)
                    if 0 <= i < buckets:
                        series[i] = int(r["n"])
                out[name] = series
        return out

    @staticmethod
    def _index(b: datetime, since: datetime, bucket_s: int) -> int:
        return int((b - since).total_seconds() // bucket_s)

    # ---- captures across rigs ---------------------------------------------------------------------
    def captures(self, f: CaptureFilters, rig: str | None, offset: int, limit: int) -> dict[str, Any]:
        """One page of captures, newest first, of every rig (or of `rig`) at the site."""
        where: list[str] = ["true"]
        args: dict[str, Any] = {"tol": f.tolerance, "offset": offset, "limit": limit}
        if f.since_ms is not None:
            where.append("c.time >= %(since)s")
            args["since"] = _dt(f.since_ms)
        if f.until_ms is not None:
            where.append("c.time < %(until)s")
            args["until"] = _dt(f.until_ms)
        if rig:
            where.append("c.rig = %(rig)s")
            args["rig"] = rig
        if f.camera:
            where.append(
                "EXISTS (SELECT 1 FROM images i WHERE i.rig = c.rig AND i.capture_id = c.capture_id "
                "AND i.label = %(camera)s)"
            )
            args["camera"] = f.camera
        if f.grid_index is not None:
            where.append("c.grid_index = %(grid)s")
            args["grid"] = f.grid_index
        if f.yaw is not None:
            where.append(YAW_CLOSE)
            args["yaw"] = f.yaw
        if f.pitch is not None:
            where.append("abs(c.pitch_deg - %(pitch)s) <= %(tol)s")
            args["pitch"] = f.pitch
        sql = (
            "SELECT c.rig, c.capture_id, c.unix_ms, c.time, c.yaw_deg, c.pitch_deg, c.grid_index, "
            "count(*) OVER () AS total, "
            "(SELECT coalesce(json_agg(json_build_object('label', i.label, 'unix_ms', i.unix_ms, "
            "'thumb', i.key_thumb IS NOT NULL, 'stored_event_id', i.stored_event_id) ORDER BY i.label), '[]') "
            "FROM images i WHERE i.rig = c.rig AND i.capture_id = c.capture_id) AS files "
            f"FROM captures c WHERE {' AND '.join(where)} ORDER BY c.time DESC, c.rig OFFSET %(offset)s LIMIT %(limit)s"
        )
        rows = self._rows(sql, args)
        total = int(rows[0]["total"]) if rows else (self._count(where, args) if offset else 0)
        items = [
            {
                "rig": r["rig"],
                "capture_id": r["capture_id"],
                "trigger_ms": r["unix_ms"] or _ms(r["time"]),
                "yaw_deg": r["yaw_deg"],
                "pitch_deg": r["pitch_deg"],
                "grid_index": r["grid_index"],
                "files": r["files"],
            }
            for r in rows
        ]
        return {"total": total, "offset": offset, "limit": limit, "items": items}

    def _count(self, where: list[str], args: dict[str, Any]) -> int:
        rows = self._rows(f"SELECT count(*) AS n FROM captures c WHERE {' AND '.join(where)}", args)
        return int(rows[0]["n"])

    def capture(self, rig: str, capture_id: str) -> dict[str, Any] | None:
        caps = self._rows(
            "SELECT rig, capture_id, unix_ms, time, yaw_deg, pitch_deg, grid_index, labels "
            "FROM captures WHERE rig = %s AND capture_id = %s",
            (rig, capture_id),
        )
        files = self.images(rig, capture_id)
        if not caps and not files:
            return None
        c: dict[str, Any] = (
            caps[0]
            if caps
            else {
                "rig": rig,
                "capture_id": capture_id,
                "unix_ms": None,
                "time": None,
                "yaw_deg": None,
                "pitch_deg": None,
                "grid_index": None,
                "labels": None,
            }
        )
        return {
            "rig": rig,
            "capture_id": capture_id,
            "trigger_ms": c["unix_ms"] or _ms(c["time"]),
            "yaw_deg": c["yaw_deg"],
            "pitch_deg": c["pitch_deg"],
            "grid_index": c["grid_index"],
            "labels": c["labels"],
            "files": files,
        }

    def images(self, rig: str, capture_id: str) -> list[dict[str, Any]]:
        rows = self._rows(
            "SELECT i.label, i.stored_event_id, i.unix_ms, i.bytes, i.sha256, i.width, i.height, i.yaw_deg, "
            "i.pitch_deg, i.key_jxl, i.key_thumb, i.key_sidecar, e.data->>'pixel_format' AS pixel_format, "
            "EXISTS (SELECT 1 FROM objects o WHERE o.rig = i.rig AND o.key = i.key_jxl) AS jxl_at_site "
            "FROM images i LEFT JOIN events e ON e.rig = i.rig AND e.event_id = i.stored_event_id AND e.time = i.time "
            "WHERE i.rig = %s AND i.capture_id = %s ORDER BY i.label",
            (rig, capture_id),
        )
        return rows

    def image(self, rig: str, capture_id: str, label: str) -> dict[str, Any] | None:
        return next((f for f in self.images(rig, capture_id) if f["label"] == label), None)

    def stored_event(self, rig: str, stored_event_id: str) -> dict[str, Any] | None:
        rows = self._rows(
            "SELECT data FROM events WHERE rig = %s AND event_id = %s AND type = %s LIMIT 1",
            (rig, stored_event_id, str(T.IMAGE_STORED)),
        )
        return rows[0]["data"] if rows else None

    def trace(self, rig: str, capture_id: str) -> dict[str, Any] | None:
        """Every event of one capture at the site, and the move that led to it (dashboard.trace builds the steps)."""
        cap = self._rows("SELECT time FROM captures WHERE rig = %s AND capture_id = %s", (rig, capture_id))
        imgs = self._rows("SELECT min(time) AS t FROM images WHERE rig = %s AND capture_id = %s", (rig, capture_id))
        t = cap[0]["time"] if cap else imgs[0]["t"] if imgs else None
        if t is None:
            return None
        ms = _ms(t) or 0
        window = {
            "rig": rig,
            "cid": capture_id,
            "lo": _dt(ms - TRACE_WINDOW_S * 1000),
            "hi": _dt(ms + TRACE_WINDOW_S * 1000),
        }
        cols = "event_id, type, source, time, store_pos, data"
        events = [
            _event(r)
            for r in self._rows(
                f"SELECT {cols} FROM events WHERE rig = %(rig)s AND time BETWEEN %(lo)s AND %(hi)s "
                "AND data->>'capture_id' = %(cid)s ORDER BY time, store_pos",
                window,
            )
        ]
        trigger = next((e for e in events if e.type == T.CAMERA_TRIGGER), None)
        move, around = None, []
        if trigger is not None:
            before = self._rows(
                f"SELECT {cols} FROM events WHERE rig = %s AND type = %s AND source = %s AND time BETWEEN %s AND %s "
                "AND (data->>'action') = 'move' ORDER BY time DESC, store_pos DESC LIMIT 1",
                (
                    rig,
                    str(T.MOTOR_CMD),
                    trigger.source,
                    _dt(trigger.time_ms - TRACE_WINDOW_S * 1000),
                    _dt(trigger.time_ms),
                ),
            )
            move = _event(before[0]) if before else None
            if move is not None:
                around = [
                    _event(r)
                    for r in self._rows(
                        f"SELECT {cols} FROM events WHERE rig = %s AND type = ANY(%s) AND time BETWEEN %s AND %s "
                        "ORDER BY time, store_pos LIMIT %s",
                        (
                            rig,
                            [str(t) for t in AROUND_TYPES],
                            _dt(move.time_ms),
                            _dt(trigger.time_ms + 1),
                            AROUND_LIMIT,
                        ),
                    )
                ]
        if not events:
            return None
        return {"rig": rig, **build_trace(capture_id, events, move, around)}

    # ---- coverage ---------------------------------------------------------------------------------
    def coverage(self, rig: str | None = None, per_rig: int = 400) -> dict[str, list[dict[str, Any]]]:
        """rig -> the latest image of each (camera, grid index) from the catalog: each rig's scan grid,
        as far as its captures have visited it."""
        rows = self._rows(
            "SELECT DISTINCT ON (c.rig, c.grid_index, i.label) c.rig, c.grid_index, c.yaw_deg, c.pitch_deg, "
            "i.label, i.capture_id, i.unix_ms, i.key_thumb IS NOT NULL AS thumb "
            "FROM captures c JOIN images i ON i.rig = c.rig AND i.capture_id = c.capture_id "
            "WHERE c.grid_index IS NOT NULL AND (%(rig)s::text IS NULL OR c.rig = %(rig)s) "
            "AND c.time > now() - interval '7 days' "
            "ORDER BY c.rig, c.grid_index, i.label, i.unix_ms DESC",
            {"rig": rig},
        )
        out: dict[str, list[dict[str, Any]]] = {}
        for r in rows:
            lst = out.setdefault(r["rig"], [])
            if len(lst) < per_rig:
                lst.append(r)
        return out
