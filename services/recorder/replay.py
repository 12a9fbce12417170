"""Replay: re-publish a recorded range to a broker at the original pace, faster, or as fast as possible.

The payloads go out byte for byte, so every envelope keeps its id: a recorder listening where the
replay lands sees duplicates, not new events. Topics can be moved to another rig name and/or under a
prefix so a replay does not drive live services (a replayed motor command would move the gimbal).
Pacing follows the recorder's receive times (its one clock), on an absolute schedule so it does not drift.
"""

from __future__ import annotations

import logging
import sqlite3
import time
import uuid
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from fgc_common import registry
from fgc_common.bus import Bus, BusOptions
from fgc_common.bus_base import topic_matches
from fgc_common.config import BrokerSettings

from .query import iter_events

log = logging.getLogger("fgc.recorder.replay")

WINDOW = 1000  # publishes not yet acknowledged before we wait for the oldest


class ReplayError(Exception):
    pass


def rewrite_topic(topic: str, from_rig: str, to_rig: str | None, prefix: str = "") -> str:
    """fgc/<from_rig>/x -> <prefix>fgc/<to_rig>/x (pure)."""
    head = registry.rig_root(from_rig) + "/"
    if to_rig and topic.startswith(head):
        topic = registry.rig_root(to_rig) + "/" + topic[len(head) :]
    return prefix + topic


def due_s(first_ms: int, received_ms: int, speed: float) -> float:
    """Seconds after the replay start at which an event received at received_ms goes out (pure)."""
    if speed <= 0:
        return 0.0
    return max(0, received_ms - first_ms) / 1000.0 / speed


@dataclass
class ReplayResult:
    published: int
    acknowledged: int
    first_ms: int | None
    last_ms: int | None


def replay(
    conn: sqlite3.Connection,
    broker: BrokerSettings,
    *,
    from_rig: str,
    to_rig: str | None = None,
    prefix: str = "",
    speed: float = 1.0,
    types: Sequence[str] | None = None,
    source: str | None = None,
    since_ms: int | None = None,
    until_ms: int | None = None,
    allowed_topics: Sequence[str] | None = None,
    connect_timeout_s: float = 10.0,
    sleep: Callable[[float], None] = time.sleep,
    monotonic: Callable[[], float] = time.monotonic,
) -> ReplayResult:
    if prefix and (prefix.startswith("/") or "#" in prefix or "+" in prefix):
        raise ReplayError(f"bad topic prefix {prefix!r}: no leading '/', no wildcards")
    rig = to_rig or from_rig
    if allowed_topics is not None:
        # the broker drops a publish its ACL denies and still acknowledges it: refuse up front instead
        denied = outside_grant(
            conn,
            allowed_topics,
            from_rig,
            to_rig,
            prefix,
            types=types,
            source=source,
            since_ms=since_ms,
            until_ms=until_ms,
        )
        if denied:
            raise ReplayError(
                f"the replay user may publish only under {', '.join(allowed_topics)} ([mosquitto] replay_topics), "
                f"not {denied}: give --prefix replay/, or grant the topics in [mosquitto] replay_topics"
            )
    # the broker user `replay` (its own role: it re-publishes other services' events; docs/security.md)
    bus = Bus(
        broker,
        rig,
        "replay",
        options=BusOptions(announce=False, client_id=f"fgc-{rig}-replay-{uuid.uuid4().hex[:8]}"),
    )
    bus.start(wait_s=connect_timeout_s)
    if not bus.connected.is_set():
        bus.stop()
        raise ReplayError(f"cannot reach the broker at {broker.host}:{broker.port}")
    pending: deque[Any] = deque()
    published = acked = 0
    first_ms = last_ms = None
    t0 = monotonic()
    try:
        for ev in iter_events(conn, types=types, source=source, since_ms=since_ms, until_ms=until_ms):
            if first_ms is None:
                first_ms = ev.received_ms
            wait = due_s(first_ms, ev.received_ms, speed) - (monotonic() - t0)
            if wait > 0:
                sleep(wait)
            kind = registry.BY_TYPE.get(ev.type)
            qos = kind.qos if kind is not None else 1
            # never retained: a replay must not overwrite the retained state live subscribers get
            pending.append(bus.publish_raw(rewrite_topic(ev.topic, from_rig, to_rig, prefix), ev.payload, qos=qos))
            published += 1
            last_ms = ev.received_ms
            while len(pending) > WINDOW:
                acked += _settle(pending.popleft())
        while pending:
            acked += _settle(pending.popleft())
        acked -= bus.refused  # acknowledged, but with "not authorized": the broker dropped them
    finally:
        bus.stop()
    log.info("replayed %d events (%d acknowledged) at speed %s", published, acked, speed)
    return ReplayResult(published, acked, first_ms, last_ms)


def outside_grant(
    conn: sqlite3.Connection,
    allowed_topics: Sequence[str],
    from_rig: str,
    to_rig: str | None,
    prefix: str,
    **filters: Any,
) -> str | None:
    """The first rewritten topic of the range that no filter of `allowed_topics` matches, or None."""
    seen: set[str] = set()
    for ev in iter_events(conn, **filters):
        if ev.topic in seen:
            continue
        seen.add(ev.topic)
        topic = rewrite_topic(ev.topic, from_rig, to_rig, prefix)
        if not any(topic_matches(f, topic) for f in allowed_topics):
            return topic
    return None


def _settle(info: Any, timeout_s: float = 30.0) -> int:
    try:
        info.wait_for_publish(timeout_s)
    except (RuntimeError, ValueError) as exc:
        log.warning("a replayed message was not sent: %s", exc)
        return 0
    return 1 if info.is_published() else 0
