"""Shared by the benchmarks (not a benchmark itself: `make bench` skips files starting with `_`)."""

from __future__ import annotations

import numpy as np


def percentile(values: list[float], p: float) -> float:
    """Linear-interpolated percentile; NaN for no values (a benchmark that got nothing says so)."""
    return float(np.percentile(values, p)) if values else float("nan")
