"""Shared by the recorder tests: valid sample events, reading the database."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

from fgc_common.envelope import make_envelope

CMD_TOPIC = "fgc/rig1/motor/cmd"
TRIGGER_TOPIC = "fgc/rig1/camera/cmd/trigger"


def cmd(i: int) -> dict[str, Any]:
    return {"command_id": f"c{i}", "action": "move", "yaw_deg": float(i % 360), "pitch_deg": 1.5}


def trigger(capture_id: str, unix_ms: int = 1_700_000_000_000, yaw: float = 10.0, pitch: float = 5.0) -> dict:
    return {"capture_id": capture_id, "unix_ms": unix_ms, "yaw_deg": yaw, "pitch_deg": pitch, "grid_index": 3}


def frame(capture_id: str, label: str, unix_ms: int = 1_700_000_000_000, frame_id: int = 1) -> dict:
    return {
        "capture_id": capture_id,
        "label": label,
        "spool_path": f"/spool/{capture_id}-{label}.frame",
        "width": 640,
        "height": 480,
        "pixel_format": "Mono8",
        "unix_ms": unix_ms,
        "yaw_deg": 10.0,
        "pitch_deg": 5.0,
        "frame_id": frame_id,
    }


def stored(capture_id: str, label: str, unix_ms: int = 1_700_000_000_000, size: int = 1234) -> dict:
    return {
        "capture_id": capture_id,
        "label": label,
        "path": f"data/{label}/{unix_ms}.jxl",
        "unix_ms": unix_ms,
        "yaw_deg": 10.0,
        "pitch_deg": 5.0,
        "width": 480,
        "height": 640,
        "bytes": size,
        "encode_ms": 12.5,
    }


def envelope(
    event_type: str, data: dict, sequence: int, source: str = "fgc/rig1/tester", time_ms: int | None = None
) -> dict:
    return make_envelope(source, event_type, data, sequence, time_ms=time_ms)


def raw(env: dict) -> bytes:
    return json.dumps(env).encode()


def db_count(db: Path, sql: str = "SELECT count(*) FROM events", args: tuple = ()) -> int:
    if not Path(db).exists():
        return -1
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return conn.execute(sql, args).fetchone()[0]
    except sqlite3.OperationalError:
        return -1
    finally:
        conn.close()


def stored_ids(db: Path, where: str = "source = 'fgc/rig1/tester'") -> list[str]:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return [r[0] for r in conn.execute(f"SELECT id FROM events WHERE {where} ORDER BY pos")]
    finally:
        conn.close()
