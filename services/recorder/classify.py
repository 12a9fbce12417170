"""Pure: one received MQTT message -> a row for `events` or for `rejected` (no I/O, clock injected)."""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from typing import Any

from fgc_common import registry
from fgc_common.bus import topic_matches
from fgc_common.registry import ErrorCode
from fgc_common.schemas import MAX_PAYLOAD_BYTES, InvalidMessage, SchemaStore, check_channel, instant_ms

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

log = logging.getLogger("fgc.recorder.classify")


@dataclass(frozen=True)
class Received:
    """What the shell hands the core: the message as it came off the wire."""

    topic: str
    payload: bytes
    retained: bool
    received_ms: int
    reconciled: bool = False  # read from a sidecar in the output directory, not received from the broker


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
    reconciled: bool = False
    # the envelope's data as validated, so that nothing parses the payload again (not stored; None when
    # the row was made otherwise)
    parsed_data: Any = field(default=None, compare=False, repr=False)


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
    """'2026-01-02T03:04:05.678Z' -> unix ms (validation has made sure it is a real instant)."""
    return instant_ms(rfc3339)


def capture_id_of(data: Any) -> str | None:
    value = data.get("capture_id") if isinstance(data, dict) else None
    return value if isinstance(value, str) else None


def owned(topic: str, rig: str) -> bool:
    """True if the topic is one of the registry's channels (someone consumes and validates it)."""
    return any(topic_matches(k.filter_for(rig), topic) for k in registry.EVENTS)


def rejected_row(msg: Received, code: str, reason: str, rig: str) -> RejectedRow:
    topic = msg.topic.encode("utf-8", "replace").decode("utf-8")  # storable whatever it holds
    return RejectedRow(
        digest=hashlib.sha256(topic.encode() + b"\0" + msg.payload).hexdigest(),
        received_ms=msg.received_ms,
        topic=topic,
        retained=msg.retained,
        code=str(code),
        reason=("sidecar: " if msg.reconciled else "") + reason[:2000],
        payload=msg.payload,
        # a consumer reports what it rejects on its topics; a sidecar's trouble only the recorder sees
        owned_topic=owned(topic, rig) and not msg.reconciled,
    )


def classify(msg: Received, schemas: SchemaStore, rig: str) -> EventRow | RejectedRow:
    """Validate like every consumer does (topic and retained copy included); never raises."""
    try:
        return _classify(msg, schemas, rig)
    except InvalidMessage as exc:
        return rejected_row(msg, exc.code, str(exc), rig)
    except Exception as exc:  # a bug in validation must not stall the store: keep the message, say why
        log.exception("classify failed on %s", msg.topic)
        return rejected_row(msg, ErrorCode.HANDLER_EXCEPTION, f"{type(exc).__name__}: {exc}", rig)


def _classify(msg: Received, schemas: SchemaStore, rig: str) -> EventRow:
    env = schemas.parse(msg.payload, MAX_PAYLOAD_BYTES)
    check_channel(env, msg.topic, msg.retained, rig)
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
        reconciled=msg.reconciled,
        parsed_data=env["data"],
    )
