"""Pure: the bandwidth cap (a token bucket) and the retry backoff, both on an injected clock."""

from __future__ import annotations

from dataclasses import dataclass, field

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)


@dataclass
class TokenBucket:
    """`rate` bytes a second on average, bursts up to `burst` bytes; rate 0 = no cap.

    take(n, now) books n bytes and returns how long to wait before sending them, so a sender that
    sleeps that long holds the average to the rate whatever its chunk sizes."""

    rate: float
    burst: float
    _tokens: float = field(default=0.0, init=False)
    _at: float | None = field(default=None, init=False)

    def take(self, nbytes: int, now: float) -> float:
        if self.rate <= 0:
            return 0.0
        if self._at is None:
            self._tokens, self._at = self.burst, now
        self._tokens = min(self.burst, self._tokens + (now - self._at) * self.rate)
        self._at = now
        self._tokens -= nbytes
        return 0.0 if self._tokens >= 0 else -self._tokens / self.rate


@dataclass
class Backoff:
    """initial, doubled after each failure up to `maximum`; reset by a success."""

    initial: float
    maximum: float
    _next: float = field(default=0.0, init=False)

    def failed(self) -> float:
        self._next = self.initial if self._next <= 0 else min(self.maximum, self._next * 2)
        return self._next

    def succeeded(self) -> None:
        self._next = 0.0
