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


# A command is refused when its envelope time is older than its kind's expiry_s plus this allowance
# (or ahead of the consumer's clock by more than it): the services of one rig share the host clock,
# so two seconds cover scheduling delays and a broker that held the message briefly, not real skew.
CLOCK_SKEW_MS = 2000


def expired_reason(
    envelope: dict[str, Any], expiry_s: int | None, now_ms: int, skew_ms: int = CLOCK_SKEW_MS
) -> str | None:
    """Why a command must not be acted on any more (None: fresh, or a kind without expiry)."""
    if not expiry_s:
        return None
    from .schemas import InvalidMessage, instant_ms

    try:
        sent = instant_ms(envelope["time"])
    except (InvalidMessage, KeyError):
        return "no valid envelope time"
    age = now_ms - sent
    if age > expiry_s * 1000 + skew_ms:
        return f"expired: sent {age / 1000:.1f} s ago, commands expire after {expiry_s} s"
    if age < -skew_ms:
        return f"dated {-age / 1000:.1f} s in the future (clock skew beyond {skew_ms} ms)"
    return None
