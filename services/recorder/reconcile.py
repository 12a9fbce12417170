"""Reconcile the catalog from the output directory: every CamEvent sidecar becomes an event, as if received.

The encoder-worker writes `<label>/<name>.json` — the exact envelope it announces — beside each .jxl
before announcing it (the transactional outbox). A broker that drops the announcement (a full queue
for the offline recorder, an expired session, a crash before its autosave) therefore loses no
capture: this scan finds the sidecar and hands its bytes to the writer, which validates and stores
them like a received message, flagged `reconciled`. The envelope id is the same, so a sidecar whose
event did arrive is a duplicate and dropped.

Runs on its own thread, never writing the database: it reads sidecars it has not handed over yet
(known names are loaded once from the `files` table), skips directories whose mtime has not
changed, and remembers only the names still on disk, so its memory follows the disk, not the run.
"""

from __future__ import annotations

import logging
import os
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

from fgc_common.registry import EventType, kind

from .classify import Received

log = logging.getLogger("fgc.recorder.reconcile")

MAX_SIDECAR_BYTES = 64 * 1024
SETTLE_NS = 2_000_000_000  # a directory changed this recently is listed again next pass (mtime granularity)


@dataclass
class Reconciler:
    output_dir: Path
    db_path: Path
    rig: str
    deliver: Callable[[Received], None]  # hands one sidecar to the writer (blocks while its inbox is full)
    clock: Callable[[], int]
    known: dict[str, set[str]] = field(default_factory=dict)  # label -> sidecar stems already handed over
    _mtimes: dict[str, int] = field(default_factory=dict)
    handed: int = 0
    passes: int = 0

    def load_known(self) -> None:
        """The stems the catalog has already (from the files table), so a restart does not reread them all."""
        try:
            conn = sqlite3.connect(f"file:{quote(str(self.db_path.resolve()))}?mode=ro", uri=True)
        except sqlite3.Error:
            return
        try:
            for path, state in conn.execute("SELECT path, state FROM files"):
                label, _, name = path.partition("/")
                if state in ("present", "undeletable") and name.endswith(".jxl"):  # still on disk
                    self.known.setdefault(label, set()).add(name[:-4])
        except sqlite3.Error as exc:
            log.warning("cannot read the catalog's files: %s", exc)
        finally:
            conn.close()

    def scan(self, stop: threading.Event | None = None) -> int:
        """One pass over <output_dir>/*/: hand over every sidecar not seen yet. Returns how many."""
        self.passes += 1
        topic = kind(EventType.IMAGE_STORED).topic
        handed = 0
        try:
            labels = [e for e in os.scandir(self.output_dir) if e.is_dir(follow_symlinks=False)]
        except OSError:
            return 0
        for d in labels:
            if stop is not None and stop.is_set():
                break
            try:
                mtime = d.stat(follow_symlinks=False).st_mtime_ns
            except OSError:
                continue
            if self._mtimes.get(d.name) == mtime:
                continue  # no entry was added or removed since the last pass
            seen = self.known.get(d.name, set())
            present: set[str] = set()
            try:
                entries = list(os.scandir(d.path))
            except OSError as exc:
                log.warning("cannot list %s: %s", d.path, exc)
                continue
            for e in entries:
                name = e.name
                if not name.endswith(".json") or name.startswith("."):
                    continue
                stem = name[:-5]
                present.add(stem)
                if stem in seen:
                    continue
                try:
                    with open(e.path, "rb") as f:
                        payload = f.read(MAX_SIDECAR_BYTES + 1)
                except OSError as exc:
                    log.warning("cannot read sidecar %s: %s", e.path, exc)
                    present.discard(stem)  # try again next pass
                    continue
                t = topic.format(rig=self.rig, label=d.name)
                self.deliver(Received(t, payload, False, self.clock(), reconciled=True))
                handed += 1
            self.known[d.name] = present  # only names still on disk: memory follows the disk
            if time.time_ns() - mtime > SETTLE_NS:
                self._mtimes[d.name] = mtime
        self.handed += handed
        if handed:
            log.info("reconcile: %d sidecar(s) handed to the writer", handed)
        return handed
