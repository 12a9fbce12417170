"""CloudEvents 1.0 envelopes: unique id (UUIDv7), per-source sequence, UTC time, source."""

from __future__ import annotations

import itertools
import threading
from typing import Any

import uuid6

from .clock import rfc3339_ms
from .registry import rig_root


def source_for(rig: str, service: str) -> str:
    return f"{rig_root(rig)}/{service}"


def new_id() -> str:
    return str(uuid6.uuid7())


def make_envelope(
    source: str,
    event_type: str,
    data: dict[str, Any],
    sequence: int,
    time_ms: int | None = None,
    event_id: str | None = None,
) -> dict[str, Any]:
    return {
        "specversion": "1.0",
        "id": event_id or new_id(),
        "source": source,
        "type": str(event_type),
        "time": rfc3339_ms(time_ms),
        "datacontenttype": "application/json",
        "dataschema": f"urn:fgc:schema:{event_type}",
        "sequence": sequence,
        "data": data,
    }


class Sequencer:
    """Per-source counter: 1, 2, 3 ... for one process life (0 is reserved for the last will)."""

    def __init__(self) -> None:
        self._counter = itertools.count(1)
        self._lock = threading.Lock()

    def next(self) -> int:
        with self._lock:
            return next(self._counter)


def expired_reason(envelope: dict[str, Any], max_age_ms: int, now_ms: int) -> str | None:
    """Why a command must not be acted on any more (None: fresh, or max_age_ms 0 = no expiry).

    Commands expire (docs/events.md): a consumer refuses one whose envelope `time` is further than
    max_age_ms from its own clock, either way (a stale one, or one from a clock far ahead) — the rule
    the camera-service applies with trigger_max_age_ms. max_age_ms defaults to the kind's expiry_s.
    """
    if not max_age_ms:
        return None
    from .schemas import InvalidMessage, instant_ms

    try:
        sent = instant_ms(envelope["time"])
    except (InvalidMessage, KeyError):
        return "has no valid envelope time"
    age = now_ms - sent
    if age > max_age_ms:
        return f"expired: sent {age / 1000:.1f} s ago, commands expire after {max_age_ms / 1000:g} s"
    if age < -max_age_ms:
        return f"is dated {-age / 1000:.1f} s in the future (more than {max_age_ms / 1000:g} s)"
    return None
