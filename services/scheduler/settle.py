"""When the settle window is complete, judged on the telemetry lines themselves (pure, no clock).

Telemetry lines come at the firmware's fixed rate, and the settle time is usually a whole number of
line periods (150 ms at 20 Hz is three). Comparing `elapsed >= settle_ms` strictly on receive times then
misses the line that completes the window about half the time, by a millisecond of jitter, and the
trigger waits for the next line: one whole period late (measured on the bus: 3-5 ms or 52-55 ms). So the
window is counted in lines at the measured line period P:

- it needs n = ceil(settle_ms / P) periods after its first line (at least one), never fewer: the trigger
  is never earlier than settle_ms in line time (a window within a tenth of a period over a whole number
  of periods counts as that number, since P itself is an estimate);
- it is complete on the first line whose stamp lies no more than half a period before first + n * P:
  jitter below P/2 can no longer push it to the next line, and a line lost on the way does not delay it.

The gateway stamps all lines of one read with one time, so under heavy load two lines can share a stamp;
the earlier one then looks up to one period later than it was (the scheduler's own receive times had
the same limit).

Until P is known (three intervals), the plain rule `elapsed >= settle_ms` applies.
"""

from __future__ import annotations

import math
from collections import deque

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

PERIOD_SLACK = 0.1  # of a period: a settle time this close above n periods counts as n
KEEP = 32  # lines the period is measured over
MIN_INTERVALS = 3


class LinePeriod:
    """The telemetry line period in ms: the span of the recent run of lines over their count.

    Over a span the stamps' jitter divides by the number of intervals (two jittered ends, not every
    interval), so 32 lines at +-8 ms jitter give the period to half a millisecond. A gap longer than
    max_gap_ms (the link was down) or a stamp before the previous one (a clock step) starts a new run;
    lines read in one burst share a stamp and still count one interval each.
    """

    def __init__(self, max_gap_ms: float, keep: int = KEEP):
        self.max_gap_ms = max_gap_ms
        self._stamps: deque[float] = deque(maxlen=keep + 1)

    def observe(self, line_ms: float) -> None:
        if self._stamps and not 0 <= line_ms - self._stamps[-1] <= self.max_gap_ms:
            self._stamps.clear()
        self._stamps.append(line_ms)

    @property
    def period_ms(self) -> float | None:
        intervals = len(self._stamps) - 1
        if intervals < MIN_INTERVALS:
            return None
        span = self._stamps[-1] - self._stamps[0]
        return span / intervals if span > 0 else None


def periods_needed(settle_ms: float, period_ms: float) -> int:
    """Whole line periods a settle window of settle_ms spans (at least one when settle_ms > 0)."""
    if settle_ms <= 0:
        return 0
    return max(1, math.ceil(settle_ms / period_ms - PERIOD_SLACK))


def window_complete(elapsed_ms: float, settle_ms: float, period_ms: float | None) -> bool:
    """True on the line that completes the settle window; elapsed_ms is this line's stamp minus the stamp
    of the window's first line."""
    if settle_ms <= 0:
        return True
    if period_ms is None or period_ms <= 0:
        return elapsed_ms + 1e-6 >= settle_ms  # float slack only
    return elapsed_ms >= (periods_needed(settle_ms, period_ms) - 0.5) * period_ms
