"""Shared by the benchmarks (not a benchmark itself: the runner skips files starting with `_`): percentiles,
summaries and best-of timing."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def percentile(values: list[float], p: float) -> float:
    """Linear-interpolated percentile; NaN for no values (a benchmark that got nothing says so)."""
    return float(np.percentile(values, p)) if values else float("nan")


def summary(values: list[float], digits: int = 2) -> dict[str, float | int]:
    """n, p50, p99, min, max of a sample (NaN when empty), rounded for the results file."""
    if not values:
        nan = float("nan")
        return {"n": 0, "p50": nan, "p99": nan, "min": nan, "max": nan}
    return {
        "n": len(values),
        "p50": round(percentile(values, 50), digits),
        "p99": round(percentile(values, 99), digits),
        "min": round(min(values), digits),
        "max": round(max(values), digits),
    }


def fmt_summary(s: dict, unit: str = "ms") -> str:
    return f"p50 {s['p50']:.1f} {unit}  p99 {s['p99']:.1f} {unit}  (n={s['n']}, max {s['max']:.1f})"


def best_of(fns: dict[str, Callable[..., object]], min_seconds: float, min_reps: int = 3) -> dict[str, dict]:
    """Wall and CPU seconds per call of each function, run interleaved (a, b, a, b, ...) after one warm-up
    each, until every one has min_reps runs and the round took min_seconds: a load change on a shared
    machine then hits every side alike. A value may be (setup, fn): setup() runs untimed and fn gets its
    result. Returns {name: {"wall": [...], "cpu": [...]}} (CPU: this process, all its threads; take min())."""
    times: dict[str, dict[str, list[float]]] = {name: {"wall": [], "cpu": []} for name in fns}
    pairs = {name: fn if isinstance(fn, tuple) else (None, fn) for name, fn in fns.items()}

    def once(name: str, setup, fn) -> None:
        arg = () if setup is None else (setup(),)
        c0, t0 = time.process_time(), time.perf_counter()
        fn(*arg)
        times[name]["wall"].append(time.perf_counter() - t0)
        times[name]["cpu"].append(time.process_time() - c0)

    for name, (setup, fn) in pairs.items():
        once(name, setup, fn)
        times[name]["wall"].clear()
        times[name]["cpu"].clear()
    started = time.perf_counter()
    while True:
        for name, (setup, fn) in pairs.items():
            once(name, setup, fn)
        if len(next(iter(times.values()))["wall"]) >= min_reps and time.perf_counter() - started >= min_seconds:
            return times
