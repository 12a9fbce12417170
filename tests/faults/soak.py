"""`make soak`: the whole simulated rig for a long run (30 min by default), retention on, printing captures,
events, database and output-disk size and the RSS of every service at the start, every few minutes
and at the end, so a leak or a growing store shows. Not part of `make test`.

    .venv/bin/python -m tests.faults.soak --minutes 30 [--cameras 4] [--keep]
"""

from __future__ import annotations

import argparse
import itertools
import os
import shutil
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

from tests.harness.fake_cameras import skip_reason, start_fake_cameras

from .rig import FIRST_ADDR, FaultRig

ROUTINE = (  # what the rig publishes every capture: pruned in the soak so that the store reaches its balance
    "fgc.motor.cmd.v1",
    "fgc.motor.event.v1",
    "fgc.scheduler.state.v1",
    "fgc.camera.trigger.v1",
    "fgc.camera.frame.v1",
    "fgc.image.stored.v1",
    "fgc.service.status.v1",
    "fgc.camera.status.v1",
)


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def dir_bytes(path: Path) -> int:
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(root, f)).st_size
            except OSError:
                pass
    return total


def snapshot(rig: FaultRig, t0: float) -> str:
    db = rig.run / "events.sqlite"
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        events = conn.execute("SELECT count(*) FROM events").fetchone()[0]
        conn.close()
    except sqlite3.Error:
        events = -1
    triggers = len(rig.probe.of_type("fgc.camera.trigger.v1"))  # the store prunes them: count them on the bus
    deleted = len(rig.probe.of_type("fgc.retention.deleted.v1"))
    db_size = sum(p.stat().st_size for p in rig.run.glob("events.sqlite*") if p.exists())
    procs = {**rig.stack.procs, "broker": rig.broker.proc}
    rss = ", ".join(f"{n} {((rss_kib(p.pid) or 0) / 1024):.0f}" for n, p in sorted(procs.items()) if p is not None)
    return (
        f"t={time.monotonic() - t0:7.0f}s  captures {triggers}  events stored {events}  "
        f"db {db_size / 1e6:.1f} MB  images {dir_bytes(rig.data) / 1e6:.1f} MB ({deleted} deleted)  RSS MiB: {rss}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="make soak")
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--cameras", type=int, default=4)
    ap.add_argument("--every", type=float, default=300.0, help="seconds between progress lines")
    ap.add_argument("--keep", action="store_true", help="keep the work directory (logs, database, images)")
    args = ap.parse_args(argv)
    reason = skip_reason()
    if reason:
        print(f"soak: {reason}", file=sys.stderr)
        return 2
    work = Path(tempfile.mkdtemp(prefix="fgc-soak-"))
    cams = start_fake_cameras(args.cameras, first=FIRST_ADDR, logdir=work / "logs")
    # retention tight enough to reach its balance within the run: images, the events of a capture and
    # retention's own deletion events (with the catalog's rows of deleted files) a few minutes, telemetry
    # one minute; errors and gaps are kept. A kept deletion event per deleted image grows the store.
    minutes = 180 / 86400
    keep = dict.fromkeys((*ROUTINE, "fgc.retention.deleted.v1"), minutes)
    keep["fgc.motor.telemetry.v1"] = 60 / 86400
    rig = FaultRig(
        work / "rig",
        list(cams),
        recorder={
            "retention": {
                "image_max_age_days": minutes,
                "events_keep_days": keep,
                "deleted_files_keep_days": minutes,
                "check_s": 5.0,
            }
        },
        scheduler={"interval_s": 1.0},
    )
    t0 = time.monotonic()
    try:
        rig.start()
        rig.wait_captures(1, timeout=120)
        print("start:", snapshot(rig, t0), flush=True)
        end = t0 + args.minutes * 60
        next_line = time.monotonic() + args.every
        for _tick in itertools.count():
            if time.monotonic() >= end:
                break
            time.sleep(min(5.0, max(0.0, end - time.monotonic())))  # under test: the soak's pace, a look every 5 s
            dead = [n for n in rig.stack.procs if not rig.stack.alive(n)]
            if dead:
                print(f"soak: {', '.join(dead)} exited; logs in {work}", file=sys.stderr)
                return 1
            if time.monotonic() >= next_line:
                print("      ", snapshot(rig, t0), flush=True)
                next_line += args.every
        print("end:  ", snapshot(rig, t0), flush=True)
    finally:
        rig.stop()
        cams.stop_all()
        if args.keep:
            print(f"work directory kept: {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
