"""`make bench`: every benchmark suite, one table, benchmarks/results.json, and the change against the results
committed last. Figures only: nothing is asserted, a target not met is a row that says NO.

Each suite runs as its own process (`benchmarks/<suite>.py --json FILE --scale S`) so one that fails or
hangs costs only its own rows. For each suite the runner notes how busy the machine was meanwhile (all
CPUs, in cores) and how much of that the suite itself used, so a figure taken under someone else's load
says so. The previous figures come from `git show HEAD:benchmarks/results.json` (else the file on disk).

usage: .venv/bin/python benchmarks/run.py [--only settle,encoder] [--skip store] [--scale 0.3] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from _report import REPO, Busy, Figure, machine, table

RESULTS = REPO / "benchmarks" / "results.json"
# in the order of the targets; each: (name, file, seconds it may take at scale 1 before it is stopped)
SUITES = [
    ("encoder", "encoder_bench.py", 420),
    ("settle", "settle_bench.py", 240),
    ("pipeline", "pipeline_bench.py", 420),
    ("store", "recorder_bench.py", 360),
    ("memory", "memory_bench.py", 300),
    ("telemetry", "telemetry_bench.py", 240),
    ("motor", "motor_bench.py", 180),
    ("fleet", "fleet_bench.py", 900),  # the site's servers: make site-setup (docs/fleet.md)
    ("site_dashboard", "site_dashboard_bench.py", 900),  # the site dashboard with 200 rigs (docs/site-dashboard.md)
]


def previous_results() -> dict | None:
    r = subprocess.run(
        ["git", "-C", str(REPO), "show", "HEAD:benchmarks/results.json"], capture_output=True, text=True, timeout=20
    )
    if r.returncode == 0:
        try:
            return json.loads(r.stdout)
        except ValueError:
            pass
    if RESULTS.exists():
        try:
            return json.loads(RESULTS.read_text())
        except ValueError:
            return None
    return None


def children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_suite(name: str, file: str, limit_s: float, scale: float, out_dir: Path) -> dict:
    out = out_dir / f"{name}.json"
    cmd = [sys.executable, str(REPO / "benchmarks" / file), "--json", str(out), "--scale", str(scale)]
    print(f"\n== {name}: {' '.join(cmd[1:2])} --scale {scale}", flush=True)
    busy, cpu0, load0, t0 = Busy().start(), children_cpu(), os.getloadavg()[0], time.monotonic()
    try:
        rc = subprocess.run(cmd, cwd=REPO, timeout=limit_s).returncode
    except subprocess.TimeoutExpired:
        rc = "timeout"
    seconds = time.monotonic() - t0
    own = (children_cpu() - cpu0) / max(seconds, 1e-9)
    info = {
        "rc": rc,
        "seconds": round(seconds, 1),
        "busy_cores": busy.stop(),
        "own_cores": round(own, 2),
        "loadavg_before": round(load0, 2),
        "loadavg_after": round(os.getloadavg()[0], 2),
    }
    if rc == 0 and out.exists():
        info.update(json.loads(out.read_text()))
    else:
        info["figures"] = [
            Figure(f"{name}.failed", f"suite {name} did not finish ({rc})", None, note="see its output above").__dict__
        ]
    return info


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma-separated suite names")
    ap.add_argument("--skip", default="", help="comma-separated suite names")
    ap.add_argument("--scale", type=float, default=1.0, help="sample counts and durations (0.3 = a quick look)")
    ap.add_argument("--no-write", action="store_true", help="do not write benchmarks/results.json")
    args = ap.parse_args()
    only = {s for s in args.only.split(",") if s}
    skip = {s for s in args.skip.split(",") if s}
    chosen = [s for s in SUITES if (not only or s[0] in only) and s[0] not in skip]
    started = time.monotonic()
    host = machine()
    previous = previous_results()
    suites: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="fgc-bench-") as tmp:
        for name, file, limit in chosen:
            suites[name] = run_suite(name, file, limit * max(1.0, args.scale), args.scale, Path(tmp))
    figures = [Figure(**f) for s in suites.values() for f in s.get("figures", [])]
    total = time.monotonic() - started
    print(f"\n== fgc benchmarks, {datetime.now(UTC).isoformat(timespec='seconds')}, {total / 60:.1f} min")
    print(
        f"machine: {host['cores']} cores {host['cpu_model']}, {host['memory_gib']} GiB, kernel {host['kernel']}, "
        f"{host['os']}; Python {host['python']}, {host['libjxl']}, imagecodecs {host['imagecodecs']}, Aravis "
        f"{host['aravis']}, {host['mosquitto']}, SQLite {host['sqlite']}; commit {host['git_commit']}"
    )
    for name, s in suites.items():
        others = max(0.0, s["busy_cores"] - s["own_cores"])
        flag = "  (under load from other processes)" if others > 0.3 else ""
        print(
            f"  {name:9} {s['seconds']:6.0f} s  machine busy {s['busy_cores']:.2f} cores, this suite "
            f"{s['own_cores']:.2f}, others {others:.2f}; load avg {s['loadavg_before']} -> {s['loadavg_after']}{flag}"
        )
    prev = {f["id"]: f for f in previous.get("figures", [])} if previous else None
    print()
    print(table(figures, prev))
    if prev is None:
        print("\n(no previous benchmarks/results.json to compare with)")
    else:
        print(f"\nprevious: {previous.get('generated', '?')} on commit {previous.get('machine', {}).get('git_commit')}")
    met = [f for f in figures if f.met is not None]
    print(f"targets met: {sum(1 for f in met if f.met)} of {len(met)} rows with a goal")
    if not args.no_write:
        all_suites = dict(suites)
        if (only or skip) and RESULTS.exists():  # a partial run replaces only its own suites
            try:
                kept = json.loads(RESULTS.read_text()).get("suites", {})
            except ValueError:
                kept = {}
            all_suites = {k: kept[k] for k in kept if k not in suites} | suites
            all_suites = {n: all_suites[n] for n, _, _ in SUITES if n in all_suites}
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "generated": datetime.now(UTC).isoformat(timespec="seconds"),
            "scale": args.scale,
            "minutes": round(total / 60, 1),
            "partial": sorted(suites) if (only or skip) else None,
            "machine": host,
            "suites": all_suites,
            "figures": [f for s in all_suites.values() for f in s.get("figures", [])],
        }
        RESULTS.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {RESULTS.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
