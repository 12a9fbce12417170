"""What retention may remove on a rig whose uplink is on (pure queries on the recorder's own store).

The rig's store already holds the answers, as events: each object the site confirmed is an
fgc.uplink.uploaded.v1 event, and the uplink's retained fgc.uplink.state.v1 carries the site's cursor
per lane. So retention (the recorder, the store's one writer) asks its own database: an image may go
once every object of it is confirmed; an event may be pruned once the site's cursor of its lane is
past it. The free-space floor is not gated: a rig whose link stays down still protects its disk, and
the uplink reports each image that left unsent (fgc.uplink.unsent.v1).
"""

from __future__ import annotations

import json
import sqlite3
import tomllib
from pathlib import Path
from typing import Protocol

from .registry import EventType
from .site_registry import BULK_TYPES, LANE_EVENTS, LANE_TELEMETRY, lane_of


class Candidate(Protocol):
    """What retention's may-delete seam is handed: an image of the catalog."""

    @property
    def event_id(self) -> str: ...
    @property
    def capture_id(self) -> str: ...


def uplink_enabled(config_path: str | Path) -> bool:
    """True when the rig TOML has an [uplink] table (a rig without one runs exactly as before)."""
    try:
        return isinstance(tomllib.loads(Path(config_path).read_text()).get("uplink"), dict)
    except (OSError, tomllib.TOMLDecodeError):
        return False


class UploadGate:
    def __init__(self, conn: sqlite3.Connection):
        self.conn = conn

    def may_delete(self, candidate: Candidate) -> bool:
        """retention's may-delete seam: every object of the image confirmed at the site."""
        return self.confirmed(candidate.event_id, candidate.capture_id)

    def confirmed(self, stored_event_id: str, capture_id: str) -> bool:
        """Every object of the image (jxl, sidecar, and the thumbnail when it has one) confirmed."""
        parts = {
            row[0]
            for row in self.conn.execute(
                "SELECT json_extract(payload, '$.data.part') FROM events WHERE capture_id = ? AND type = ? "
                "AND json_extract(payload, '$.data.stored_event_id') = ?",
                (capture_id, str(EventType.UPLINK_UPLOADED), stored_event_id),
            )
        }
        need = {"jxl", "sidecar"}
        row = self.conn.execute(
            "SELECT json_extract(payload, '$.data.thumbnail_path') FROM events WHERE id = ?", (stored_event_id,)
        ).fetchone()
        if row is not None and row[0]:
            need.add("thumb")
        return need <= parts

    def cursors(self) -> dict[str, int]:
        """The site's cursor per lane, from the newest state event the uplink published (0: none yet)."""
        row = self.conn.execute(
            "SELECT payload FROM events WHERE type = ? ORDER BY pos DESC LIMIT 1", (str(EventType.UPLINK_STATE),)
        ).fetchone()
        out = {LANE_EVENTS: 0, LANE_TELEMETRY: 0}
        if row is not None:
            try:
                got = json.loads(row[0])["data"]["cursors"]
                out.update({k: int(v) for k, v in got.items() if k in out})
            except (ValueError, KeyError, TypeError):
                pass
        return out

    def prune_limit(self, event_type: str) -> int:
        """The highest store position of this type's lane that the site holds."""
        return self.cursors()[lane_of(event_type)]


__all__ = ["BULK_TYPES", "UploadGate", "uplink_enabled"]
