"""Shared by the benchmarks: one figure's record, a suite's report (printed, and written as JSON for the
runner), the machine and library versions, and how busy the machine was while a figure was taken."""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import sqlite3
import subprocess
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Figure:
    """One measured figure. `target` is the issue's target number (1-6), None for a supporting figure.

    `limit` is what the figure is held against (a library's own speed, a bound, a baseline measured in the
    same run), `ratio` the figure over it, `goal` the target as text and `met` whether it is reached
    (None: no goal, a figure for the record)."""

    id: str
    figure: str
    value: float | None
    unit: str = ""
    target: int | None = None
    limit: str = ""
    ratio: float | None = None
    goal: str = ""
    met: bool | None = None
    note: str = ""


@dataclass
class Report:
    suite: str
    figures: list[Figure] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)
    started: float = field(default_factory=time.monotonic)

    def add(self, *args: Any, **kwargs: Any) -> Figure:
        f = Figure(*args, **kwargs)
        self.figures.append(f)
        return f

    def detail(self, key: str, value: Any) -> None:
        self.details[key] = value

    def write(self, path: str | None) -> None:
        """Print the suite's figures; with a path, write them as JSON for benchmarks/run.py."""
        print(table(self.figures), flush=True)
        if path:
            out = {
                "suite": self.suite,
                "seconds": round(time.monotonic() - self.started, 1),
                "figures": [asdict(f) for f in self.figures],
                "details": self.details,
            }
            Path(path).write_text(json.dumps(out, indent=1, default=_jsonable))


def _jsonable(v: Any) -> Any:
    if hasattr(v, "item"):
        return v.item()  # numpy scalars
    return str(v)


def suite_args(description: str) -> argparse.ArgumentParser:
    """The options every suite takes: --json (for the runner) and --scale (fewer/more samples)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--json", help="write the figures here (benchmarks/run.py does)")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply sample counts and durations (0.2 = quick)")
    return ap


def scaled(n: float, scale: float, minimum: int = 1) -> int:
    return max(minimum, int(round(n * scale)))


# ---- the one table -------------------------------------------------------------------------------
def _num(v: float | None, unit: str = "") -> str:
    if v is None or v != v:  # None or NaN
        return "-"
    text = f"{v:,.0f}" if abs(v) >= 1000 else f"{v:.3g}" if abs(v) < 10 else f"{v:.1f}"
    return f"{text} {unit}".strip()


def table(figures: list[Figure], previous: dict[str, dict] | None = None) -> str:
    """target | figure | value | limit/baseline | ratio | goal | met [| previous value, change]."""
    head = ["T", "figure", "value", "limit / baseline", "ratio", "goal", "met"]
    if previous is not None:
        head += ["previous", "now/prev"]
    rows = [head]
    for f in figures:
        met = "-" if f.met is None else "yes" if f.met else "NO"
        row = [str(f.target or ""), f.figure, _num(f.value, f.unit), f.limit, _num(f.ratio), f.goal, met]
        if previous is not None:
            old = previous.get(f.id)
            old_v = old.get("value") if old else None
            change = f.value / old_v if (old_v and f.value is not None and old_v == old_v) else None
            row += [_num(old_v, f.unit), _num(change)]
        rows.append(row)
    widths = [min(60, max(len(r[i]) for r in rows)) for i in range(len(head))]
    lines = []
    for n, r in enumerate(rows):
        lines.append("  ".join(c[: widths[i]].ljust(widths[i]) for i, c in enumerate(r)).rstrip())
        if n == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


# ---- the machine ----------------------------------------------------------------------------------
def _run(cmd: list[str]) -> str:
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return (r.stdout + r.stderr).strip()


def machine() -> dict[str, Any]:
    """Core count, CPU model, kernel and the versions of everything a figure depends on."""
    import imagecodecs
    import numpy
    import paho.mqtt

    cpu = ""
    try:
        m = re.search(r"^model name\s*:\s*(.+)$", Path("/proc/cpuinfo").read_text(), re.M)
        cpu = m.group(1) if m else platform.processor()
    except OSError:
        cpu = platform.processor()
    mosq = _run([shutil.which("mosquitto") or "/usr/sbin/mosquitto", "-h"]).splitlines()
    aravis = _run(["pkg-config", "--modversion", "aravis-0.8"])
    mem_kib = 0
    try:
        mem_kib = int(re.search(r"MemTotal:\s+(\d+)", Path("/proc/meminfo").read_text()).group(1))
    except (OSError, AttributeError):
        pass
    commit = _run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"])
    dirty = bool(_run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"]))
    return {
        "cores": os.cpu_count(),
        "cpu_model": cpu,
        "memory_gib": round(mem_kib / 1024 / 1024, 1),
        "kernel": platform.release(),
        "os": _os_name(),
        "python": platform.python_version(),
        "libjxl": imagecodecs.jpegxl_version(),
        "imagecodecs": imagecodecs.__version__,
        "numpy": numpy.__version__,
        "aravis": aravis or "unknown",
        "mosquitto": mosq[0] if mosq else "unknown",
        "paho_mqtt": paho.mqtt.__version__,
        "sqlite": sqlite3.sqlite_version,
        "git_commit": commit + ("+dirty" if dirty else ""),
    }


def _os_name() -> str:
    try:
        m = re.search(r'^PRETTY_NAME="?([^"\n]+)', Path("/etc/os-release").read_text(), re.M)
        return m.group(1) if m else ""
    except OSError:
        return ""


class Busy:
    """How busy the whole machine was between start() and stop(): /proc/stat, all CPUs, in cores."""

    def __init__(self) -> None:
        self._t0: tuple[float, float] | None = None

    @staticmethod
    def _read() -> tuple[float, float]:
        f = [float(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        idle = f[3] + (f[4] if len(f) > 4 else 0.0)
        return sum(f) - idle, sum(f)

    def start(self) -> Busy:
        self._t0 = self._read()
        return self

    def stop(self) -> float:
        """Busy cores (0 .. core count) averaged over the interval."""
        assert self._t0 is not None
        busy1, total1 = self._read()
        busy0, total0 = self._t0
        cores = os.cpu_count() or 1
        return round(cores * (busy1 - busy0) / max(1.0, total1 - total0), 2)
