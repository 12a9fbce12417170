"""Export a recorded range to MCAP: one JSON-schema channel per event type, so it opens in Foxglove.

Each message is the whole envelope as received; its channel's schema is the envelope schema with
`data` replaced by the type's own schema (their $defs hoisted to the root so local $refs resolve).
log_time is the recorder's receive time, publish_time the envelope time.
"""

from __future__ import annotations

import copy
import json
import logging
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from fgc_common import __version__
from fgc_common.schemas import SchemaStore

from .query import iter_events

log = logging.getLogger("fgc.recorder.mcap_export")


def channel_schema(store: SchemaStore, event_type: str) -> dict[str, Any]:
    """The envelope schema with `data` bound to event_type's schema, self-contained (pure)."""
    env = copy.deepcopy(store.envelope_schema)
    data = copy.deepcopy(store.data_schema(event_type))
    defs = data.pop("$defs", {})
    data.pop("$schema", None)
    data.pop("$id", None)
    env["$id"] = f"urn:fgc:schema:envelope:{event_type}"
    env["title"] = event_type
    env["properties"]["type"] = {"const": event_type}
    env["properties"]["data"] = data
    if defs:
        env.setdefault("$defs", {}).update(defs)
    return env


@dataclass
class ExportResult:
    messages: int = 0
    channels: dict[str, int] = field(default_factory=dict)  # event type -> messages


def export(
    conn: sqlite3.Connection,
    out: str | Path,
    store: SchemaStore,
    *,
    types: Sequence[str] | None = None,
    source: str | None = None,
    since_ms: int | None = None,
    until_ms: int | None = None,
    compression: str = "zstd",
) -> ExportResult:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    result = ExportResult()
    channel_ids: dict[str, int] = {}
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
    with open(tmp, "wb") as f:
        writer = Writer(f, compression=comp)
        writer.start(profile="", library=f"fgc-recorder {__version__}")
        for ev in iter_events(conn, types=types, source=source, since_ms=since_ms, until_ms=until_ms):
            cid = channel_ids.get(ev.type)
            if cid is None:
                schema = channel_schema(store, ev.type)
                sid = writer.register_schema(name=ev.type, encoding="jsonschema", data=json.dumps(schema).encode())
                cid = writer.register_channel(
                    topic=ev.type,
                    message_encoding="json",
                    schema_id=sid,
                    metadata={"dataschema": f"urn:fgc:schema:{ev.type}"},
                )
                channel_ids[ev.type] = cid
            writer.add_message(
                channel_id=cid,
                log_time=ev.received_ms * 1_000_000,
                data=ev.payload,
                publish_time=ev.time_ms * 1_000_000,
                sequence=ev.sequence % 2**32,
            )
            result.messages += 1
            result.channels[ev.type] = result.channels.get(ev.type, 0) + 1
        writer.finish()
    tmp.replace(out)  # a half-written export never carries the final name
    log.info("exported %d events on %d channels to %s", result.messages, len(result.channels), out)
    return result
