"""Pure scheduling core: which spool file to work on next, with per-file exponential retry backoff.

No I/O and no clock of its own (callers pass `now`), so retry timing is unit-tested without sleeping.
Entries are spool paths; adding one that is already waiting is a no-op, so an event and a spool scan
naming the same file never make two jobs.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass, field

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)


@dataclass
class Backlog:
    retry_initial_s: float = 1.0
    retry_max_s: float = 60.0
    _heap: list[tuple[float, int, str]] = field(default_factory=list)
    _due: dict[str, float] = field(default_factory=dict)  # waiting key -> its due time
    _failures: dict[str, int] = field(default_factory=dict)
    _busy: set[str] = field(default_factory=set)
    _order: itertools.count[int] = field(default_factory=itertools.count)

    def __len__(self) -> int:
        return len(self._due) + len(self._busy)

    def __contains__(self, key: str) -> bool:
        return key in self._due or key in self._busy

    def add(self, key: str, now: float) -> bool:
        """Queue key to run at once (arrival order among equals); False when it is already queued or running."""
        if key in self:
            return False
        self._push(key, now)
        return True

    def _push(self, key: str, due: float) -> None:
        self._due[key] = due
        heapq.heappush(self._heap, (due, next(self._order), key))

    def next_due(self) -> float | None:
        """When the earliest waiting entry is due (None when nothing waits)."""
        return self._heap[0][0] if self._heap else None

    def pop(self, now: float) -> str | None:
        """The earliest entry that is due, marked busy until done() or failed(); None if nothing is due."""
        if not self._heap or self._heap[0][0] > now:
            return None
        _, _, key = heapq.heappop(self._heap)
        del self._due[key]
        self._busy.add(key)
        return key

    def done(self, key: str) -> None:
        """Finished for good (stored, a no-op, or rejected): forget it and its failure count."""
        self._busy.discard(key)
        self._failures.pop(key, None)

    def failed(self, key: str, now: float) -> float:
        """Retry later: the delay doubles per consecutive failure up to retry_max_s. Returns the delay."""
        self._busy.discard(key)
        n = self._failures.get(key, 0)
        self._failures[key] = n + 1
        delay: float = min(self.retry_max_s, self.retry_initial_s * 2.0**n)
        self._push(key, now + delay)
        return delay

    def failures(self, key: str) -> int:
        return self._failures.get(key, 0)
