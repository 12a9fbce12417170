"""Pure: per-source sequence tracking -> gaps, tolerant of late, duplicate and reordered arrivals.

A source counts 1, 2, 3 ... for one process life; a 1 after higher numbers is a restart, 0 is the
last will the broker publishes on the source's behalf and is outside the count. MQTT orders messages
per topic only and paho may send a QoS 0 message ahead of queued QoS 1 ones, so a missing number is
held as a *hole* for `grace_ms` and reported only if it has not arrived by then.

Bounded: at most `max_sources` sources are tracked (the least recently seen is forgotten, its open
holes reported at once, so clients inventing source names cannot grow it), and at most MAX_HOLES
holes per source (the oldest is reported early).
"""

from __future__ import annotations

import copy
import logging
from collections import OrderedDict
from dataclasses import dataclass, field

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

log = logging.getLogger("fgc.recorder.gaps")

MAX_HOLES = 256


@dataclass(frozen=True)
class Gap:
    source: str
    expected: int  # first missing sequence number
    received: int  # the number that arrived instead (revealed the gap)
    missing: int  # how many numbers from `expected` on never arrived
    detected_ms: int


@dataclass(frozen=True)
class _Hole:
    start: int  # first missing
    end: int  # last missing (inclusive)
    received: int
    deadline_ms: int


@dataclass
class _Source:
    last: int  # highest sequence seen in this life
    holes: list[_Hole] = field(default_factory=list)


@dataclass
class Stats:
    restarts: int = 0
    late: int = 0  # filled a hole
    stale: int = 0  # at or below `last` and not in a hole (replayed or reordered beyond the grace)
    wills: int = 0


class GapTracker:
    def __init__(self, grace_ms: int = 0, initial: dict[str, int] | None = None, max_sources: int = 1024):
        self.grace_ms = grace_ms
        self.max_sources = max_sources
        self._sources: OrderedDict[str, _Source] = OrderedDict(
            (s, _Source(last)) for s, last in list((initial or {}).items())[-max_sources:]
        )
        self._evicted: set[str] = set()
        self.stats = Stats()

    def __len__(self) -> int:
        return len(self._sources)

    def take_evicted(self) -> set[str]:
        """Sources forgotten since the last call (the store deletes their saved state)."""
        out, self._evicted = self._evicted, set()
        return out

    def clone(self) -> GapTracker:
        """A copy to observe a batch on before its transaction commits (one per batch, so no deepcopy:
        a _Hole is never changed once made, only replaced, so the copies share them)."""
        out = GapTracker.__new__(GapTracker)
        out.grace_ms, out.max_sources = self.grace_ms, self.max_sources
        out._sources = OrderedDict((name, _Source(s.last, list(s.holes))) for name, s in self._sources.items())
        out._evicted = set(self._evicted)
        out.stats = copy.copy(self.stats)
        return out

    def last(self, source: str) -> int | None:
        s = self._sources.get(source)
        return s.last if s else None

    def pending(self) -> int:
        return sum(len(s.holes) for s in self._sources.values())

    def next_deadline(self) -> int | None:
        """When the earliest hole must be reported (None: no holes)."""
        return min((h.deadline_ms for s in self._sources.values() for h in s.holes), default=None)

    def observe(self, source: str, sequence: int, now_ms: int) -> list[Gap]:
        """Feed one newly stored event; returns gaps that are certain now (holes closed by a restart)."""
        if sequence == 0:
            self.stats.wills += 1
            return []
        s = self._sources.get(source)
        if s is None:
            # first sight of a source: no history to compare with (numbers before it predate the store)
            self._sources[source] = _Source(sequence)
            self._evicted.discard(source)
            return self._evict(now_ms)
        self._sources.move_to_end(source)
        if sequence == s.last + 1:
            s.last = sequence
            return []
        if sequence > s.last + 1:
            s.holes.append(_Hole(s.last + 1, sequence - 1, sequence, now_ms + self.grace_ms))
            s.last = sequence
            if len(s.holes) > MAX_HOLES:
                return [self._gap(source, s.holes.pop(0), now_ms)]
            return []
        if sequence == 1:
            # a new process life: what the old life still owes can no longer arrive in order
            self.stats.restarts += 1
            out = [self._gap(source, h, now_ms) for h in s.holes]
            self._sources[source] = _Source(1)
            return out
        if self._fill(s, sequence):
            self.stats.late += 1
        else:
            self.stats.stale += 1
        return []

    def _evict(self, now_ms: int) -> list[Gap]:
        out: list[Gap] = []
        while len(self._sources) > self.max_sources:
            name, s = self._sources.popitem(last=False)
            self._evicted.add(name)
            out += [self._gap(name, h, now_ms) for h in s.holes]
        return out

    def expire(self, now_ms: int) -> list[Gap]:
        """Holes whose grace ran out become gaps."""
        out: list[Gap] = []
        for name, s in self._sources.items():
            keep = []
            for h in s.holes:
                if h.deadline_ms <= now_ms:
                    out.append(self._gap(name, h, now_ms))
                else:
                    keep.append(h)
            s.holes = keep
        return out

    @staticmethod
    def _gap(source: str, h: _Hole, now_ms: int) -> Gap:
        return Gap(source, h.start, h.received, h.end - h.start + 1, now_ms)

    @staticmethod
    def _fill(s: _Source, sequence: int) -> bool:
        for i, h in enumerate(s.holes):
            if h.start <= sequence <= h.end:
                parts = []
                if h.start < sequence:
                    parts.append(_Hole(h.start, sequence - 1, h.received, h.deadline_ms))
                if sequence < h.end:
                    parts.append(_Hole(sequence + 1, h.end, h.received, h.deadline_ms))
                s.holes[i : i + 1] = parts
                return True
        return False
