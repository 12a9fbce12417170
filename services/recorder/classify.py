"""Pure: one received MQTT message -> a row for `events` or for `rejected` (no I/O, clock injected)."""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from fgc_common import registry
from fgc_common.bus import topic_matches
from fgc_common.registry import ErrorCode
from fgc_common.schemas import MAX_PAYLOAD_BYTES, InvalidMessage, SchemaStore

log = logging.getLogger("fgc.recorder.classify")


@dataclass(frozen=True)
class Received:
    """What the shell hands the core: the message as it came off the wire."""

    topic: str
    payload: bytes
    retained: bool
    received_ms: int


@dataclass(frozen=True)
class EventRow:
    id: str
    type: str
    source: str
    sequence: int
    time: str
    time_ms: int
    received_ms: int
    topic: str
    retained: bool
    capture_id: str | None
    payload: bytes


@dataclass(frozen=True)
class RejectedRow:
    digest: str
    received_ms: int
    topic: str
    retained: bool
    code: str
    reason: str
    payload: bytes
    owned_topic: bool  # some service consumes this topic, so that service reports the error


def time_ms_of(rfc3339: str) -> int:
    """'2026-01-02T03:04:05.678Z' -> unix ms (the envelope schema guarantees this exact shape)."""
    return int(datetime.fromisoformat(rfc3339.replace("Z", "+00:00")).timestamp() * 1000)


def capture_id_of(data: Any) -> str | None:
    value = data.get("capture_id") if isinstance(data, dict) else None
    return value if isinstance(value, str) else None


def owned(topic: str, rig: str) -> bool:
    """True if the topic is one of the registry's channels (someone consumes and validates it)."""
    return any(topic_matches(k.filter_for(rig), topic) for k in registry.EVENTS)


def classify(msg: Received, schemas: SchemaStore, rig: str) -> EventRow | RejectedRow:
    """Validate like every consumer does, plus: the type must belong on the topic it came on."""
    try:
        env = schemas.parse(msg.payload, MAX_PAYLOAD_BYTES)
        kind = registry.kind(env["type"])
        if not topic_matches(kind.filter_for(rig), msg.topic):
            raise InvalidMessage(
                ErrorCode.INPUT_TOPIC_MISMATCH,
                f"type {env['type']!r} does not belong on {msg.topic!r} (expected {kind.topic})",
            )
    except InvalidMessage as exc:
        return RejectedRow(
            digest=hashlib.sha256(msg.topic.encode() + b"\0" + msg.payload).hexdigest(),
            received_ms=msg.received_ms,
            topic=msg.topic,
            retained=msg.retained,
            code=exc.code,
            reason=str(exc),
            payload=msg.payload,
            owned_topic=owned(msg.topic, rig),
        )
    return EventRow(
        id=env["id"],
        type=env["type"],
        source=env["source"],
        sequence=env["sequence"],
        time=env["time"],
        time_ms=time_ms_of(env["time"]),
        received_ms=msg.received_ms,
        topic=msg.topic,
        retained=msg.retained,
        capture_id=capture_id_of(env["data"]),
        payload=msg.payload,
    )
