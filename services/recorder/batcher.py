"""Pure: when to commit the messages collected so far (group commit with a size and an age bound).

A batch is committed as soon as nothing more is waiting (the broker holds at most its inflight window
of un-acked QoS 1 messages, so waiting for a full batch would only stall it), when it reaches
`batch_max` messages, or when its oldest message has waited `batch_ms` while more kept arriving.
"""

from __future__ import annotations

from dataclasses import dataclass

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)


@dataclass
class Batcher:
    batch_max: int
    batch_ms: int
    size: int = 0
    first_ms: int | None = None

    def add(self, now_ms: int) -> None:
        if self.size == 0:
            self.first_ms = now_ms
        self.size += 1

    def due(self, now_ms: int, more_waiting: bool) -> bool:
        if self.size == 0:
            return False
        if not more_waiting or self.size >= self.batch_max:
            return True
        assert self.first_ms is not None
        return now_ms - self.first_ms >= self.batch_ms

    def reset(self) -> None:
        self.size = 0
        self.first_ms = None
