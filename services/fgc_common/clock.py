"""Wall-clock helpers in the formats the envelope uses (RFC 3339 UTC with ms, unix ms)."""

from __future__ import annotations

import time
from datetime import UTC, datetime


def unix_ms() -> int:
    return time.time_ns() // 1_000_000


def rfc3339_ms(ms: int | None = None) -> str:
    """RFC 3339 in UTC with exactly three fraction digits, e.g. 2026-12-13T02:45:40.123Z."""
    if ms is None:
        ms = unix_ms()
    dt = datetime.fromtimestamp(ms / 1000, tz=UTC)
    return dt.strftime("%Y-%m-%dT%H:%M:%S.") + f"{ms % 1000:03d}Z"
