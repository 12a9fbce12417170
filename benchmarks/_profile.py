"""Shared by the benchmarks: sample a running service with py-spy (when installed: `pip install py-spy`)
and summarise the collapsed stacks into the functions that take the time."""

from __future__ import annotations

import collections
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path


def py_spy() -> str | None:
    found = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    return found if Path(found).exists() else None


class Sampler:
    """py-spy record on one process from start() until stop(); raw collapsed stacks go to `path`.
    Does nothing when py-spy is not installed (a profile is an extra, not part of the figures)."""

    def __init__(self, pid: int, path: Path, rate: int = 100):
        self.pid, self.path, self.rate = pid, Path(path), rate
        self.proc: subprocess.Popen | None = None

    def start(self) -> Sampler:
        binary = py_spy()
        if binary is None:
            print("py-spy not installed: no profile (pip install py-spy)")
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        cmd = [binary, "record", "--pid", str(self.pid), "--format", "raw", "--rate", str(self.rate)]
        # --gil: only the thread holding the GIL, i.e. Python doing work, not threads waiting in select()
        cmd += ["--gil", "--threads", "--output", str(self.path), "--nonblocking"]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return self

    def stop(self) -> Path | None:
        if self.proc is None:
            return None
        self.proc.send_signal(signal.SIGINT)  # py-spy writes its file on SIGINT
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        return self.path if self.path.exists() else None


def _short(frame: str) -> str:
    """'handle (scheduler/core.py:120)' -> 'handle (scheduler/core.py)'."""
    name, _, where = frame.partition(" (")
    if not where:
        return frame
    path = where.split(":")[0]
    parts = Path(path).parts
    return f"{name} ({'/'.join(parts[-2:])})"


def summarise(path: Path, top: int = 15, thread: str | None = None) -> dict:
    """Share of samples per function, inclusive (anywhere on the stack) and self (on top of it).
    With `thread`, only the stacks of threads whose name contains it."""
    self_n: collections.Counter[str] = collections.Counter()
    incl: collections.Counter[str] = collections.Counter()
    total = 0
    for line in Path(path).read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack or not n.isdigit():
            continue
        frames = stack.split(";")
        if thread is not None and not any(thread in f for f in frames[:2]):
            continue
        frames = [_short(f) for f in frames if not f.startswith(("thread ", "process "))]
        if not frames:
            continue
        total += int(n)
        self_n[frames[-1]] += int(n)
        for f in set(frames):
            incl[f] += int(n)
    pct = lambda c: round(100.0 * c / total, 1) if total else 0.0  # noqa: E731
    return {
        "samples": total,
        "inclusive": [(pct(c), f) for f, c in incl.most_common(top)],
        "self": [(pct(c), f) for f, c in self_n.most_common(top)],
    }


def print_summary(title: str, s: dict, top: int = 12) -> None:
    print(f"profile {title}: {s['samples']} samples")
    print("  inclusive: " + "; ".join(f"{p}% {f}" for p, f in s["inclusive"][:top]))
    print("  self:      " + "; ".join(f"{p}% {f}" for p, f in s["self"][:top]))


class PerfSampler:
    """`perf record -g` on one process (C++: the camera-service) from start() until stop(); the report is
    summarised to the symbols that take the time. Does nothing without perf (apt-get install linux-perf)."""

    def __init__(self, pid: int, path: Path, freq: int = 499):
        self.pid, self.path, self.freq = pid, Path(path), freq
        self.proc: subprocess.Popen | None = None

    def start(self) -> PerfSampler:
        binary = shutil.which("perf")
        if binary is None:
            print("perf not installed: no profile of the camera-service")
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        cmd = [binary, "record", "-F", str(self.freq), "-g", "-p", str(self.pid), "-o", str(self.path)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return self

    def stop(self, top: int = 15) -> list[str]:
        if self.proc is None:
            return []
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        cmd = ["perf", "report", "-i", str(self.path), "--stdio", "--no-children", "--sort", "dso,sym", "-g", "none"]
        for _ in range(3):  # perf record may still be writing its header right after it exited
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
            lines = [" ".join(ln.split()) for ln in r.stdout.splitlines() if ln.strip() and not ln.startswith("#")]
            lines = [ln for ln in lines if "%" in ln]
            if lines:
                return lines[:top]
            time.sleep(1.0)
        return []
