"""Pure: the live tail — the last events seen on the bus, each with a serial number, filterable by type,
topic and source (what `mosquitto_sub` shows, decoded)."""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass
from typing import Any

from fgc_common.bus import topic_matches

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

SUMMARY_CHARS = 240


@dataclass(frozen=True)
class TailEntry:
    seq: int
    received_ms: int
    time: str
    type: str
    topic: str
    source: str
    retained: bool
    id: str
    data: dict[str, Any]

    def view(self) -> dict[str, Any]:
        summary = json.dumps(self.data, separators=(",", ":"))
        if len(summary) > SUMMARY_CHARS:
            summary = summary[: SUMMARY_CHARS - 1] + "…"
        return {
            "seq": self.seq,
            "received_ms": self.received_ms,
            "time": self.time,
            "type": self.type,
            "topic": self.topic,
            "source": self.source,
            "retained": self.retained,
            "id": self.id,
            "summary": summary,
            "data": self.data,
        }


def matches(entry: TailEntry, type_: str | None, topic: str | None, source: str | None) -> bool:
    """type: exact or a prefix ('fgc.camera'); topic: an MQTT filter (wildcards allowed) or a substring;
    source: a substring of the envelope source."""
    if type_ and not entry.type.startswith(type_):
        return False
    if topic:
        wild = "+" in topic or "#" in topic
        if not (topic_matches(topic, entry.topic) if wild else topic in entry.topic):
            return False
    return not (source and source not in entry.source)


class Tail:
    def __init__(self, size: int = 2000):
        self._entries: deque[TailEntry] = deque(maxlen=size)
        self._seq = 0

    @property
    def last_seq(self) -> int:
        return self._seq

    def add(self, topic: str, env: dict[str, Any], retained: bool, now_ms: int) -> TailEntry:
        self._seq += 1
        data = env.get("data")
        entry = TailEntry(
            self._seq,
            now_ms,
            str(env.get("time", "")),
            str(env.get("type", "")),
            topic,
            str(env.get("source", "")),
            retained,
            str(env.get("id", "")),
            data if isinstance(data, dict) else {},
        )
        self._entries.append(entry)
        return entry

    def query(
        self,
        *,
        after: int = 0,
        type_: str | None = None,
        topic: str | None = None,
        source: str | None = None,
        limit: int = 100,
    ) -> list[TailEntry]:
        """The newest `limit` entries after serial `after` that match, oldest first."""
        hits = [e for e in self._entries if e.seq > after and matches(e, type_, topic, source)]
        return hits[-limit:] if limit > 0 else []
