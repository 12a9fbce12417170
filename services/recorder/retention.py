"""Retention's shell, owned by the recorder: it knows the catalog, and it is the only writer of the event store.

What may be deleted is decided by the pure plan (retention_policy.py: age against the newest capture,
an hourly cap, the newest minutes kept from the floor, the may-delete seam); this module reads the
catalog for it, unlinks, and records. Only files whose CamEvent is in the catalog (the `files` table)
are candidates, so a frame the catalog does not know yet is never deleted.

A deletion: the files row is marked `deleting` (committed), the .jxl, thumbnail and sidecar are
unlinked, then the fgc.retention.deleted.v1 event is stored with the row marked `deleted` in one
transaction, then published. A crash in between is finished at the next start (the row still says
`deleting`). A file that cannot be unlinked (read-only mount, immutable, a permission) is reported
with an `retention.delete_failed` error naming it, its row marked `undeletable`, and retention goes
on: no event claims it is gone, and each start tries such files again (a few a start).

Event store: rows of the types in `events_keep_days` older than that, `rejected` and `gaps` rows
older than theirs, the catalog's rows of files deleted longer ago than `deleted_files_keep_days`, a
bounded number per step so ingestion never waits long; freed pages are reused (and given back to
the OS with incremental vacuum where the file has it), so the size stays flat.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from fgc_common.registry import ErrorCode, EventType, kind
from fgc_common.schemas import instant_ms

from .classify import EventRow
from .retention_policy import (
    DAY_MS,
    Candidate,
    DeletionBudget,
    MayDelete,
    RetentionSettings,
    everything_deletable,
    plan_images,
)
from .store import EventStore

__all__ = ["Retention", "RetentionSettings", "free_bytes"]

log = logging.getLogger("fgc.recorder.retention")

HOUR_MS = 3_600_000
SCAN_FACTOR = 20  # rows a step reads past refused candidates: files_per_step times this
_COLS = "path, label, capture_id, unix_ms, bytes, sha256, event_id"


def free_bytes(path: Path) -> int:
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def _candidate(row: tuple[Any, ...], reason: str = "", now_ms: int = 0) -> Candidate:
    """A row of _COLS (path ... event_id); with a reason, as planned for deletion at now_ms."""
    c = Candidate(*row)
    return replace(c, reason=reason, age_s=max(0.0, (now_ms - c.unix_ms) / 1000)) if reason else c


def _companions(jxl: Path) -> list[Path]:
    stem = jxl.name.removesuffix(".jxl")
    return [jxl, jxl.with_name(f"{stem}.thumb.jpg"), jxl.with_name(f"{stem}.json")]


def _on_disk(jxl: Path) -> int:
    size = 0
    for p in _companions(jxl):
        try:
            size += p.stat().st_size
        except OSError:
            pass
    return size


class Undeletable(OSError):
    """One of an image's files could not be unlinked; `path` names it."""

    def __init__(self, path: Path, exc: OSError):
        super().__init__(exc.errno, exc.strerror)
        self.path = path

    def __str__(self) -> str:
        return f"cannot delete {self.path}: {self.strerror}"


@dataclass
class Retention:
    settings: RetentionSettings
    store: EventStore
    output_dir: Path
    rig: str
    envelope: Callable[[str, dict[str, Any]], dict[str, Any]]  # the bus's builder (source + sequence)
    publish: Callable[[dict[str, Any]], None]
    report: Callable[..., None]  # bus.error
    free: Callable[[Path], int] = free_bytes
    # the uplink is on (fgc_common.uplink_gate): images by age only once the site confirmed them, and
    # events only as far as the site holds them; the free-space floor is never gated (retention_policy)
    may_delete: MayDelete = everything_deletable
    prune_upto: Callable[[str], int] | None = None
    monotonic: Callable[[], float] = time.monotonic
    deleted: int = 0
    failed: int = 0
    pruned: int = 0
    _disk_full_reported: bool = False
    _budget: DeletionBudget | None = field(default=None, repr=False)

    @property
    def budget(self) -> DeletionBudget:
        if self._budget is None:
            self._budget = DeletionBudget(self.settings.max_deletions_per_hour, self.monotonic)
        return self._budget

    # ---- at start -------------------------------------------------------------------------------
    def start(self, now_ms: int) -> None:
        """Seed the hourly budget from the catalog, finish what a crash left `deleting`, retry a few
        `undeletable` files. Never raises for a file: each one that fails is reported and marked."""
        conn = self.store._c()
        since = now_ms - HOUR_MS  # each on an index: the catalog may hold millions of present files
        recent = conn.execute(
            "SELECT count(*) FROM files INDEXED BY files_deleted WHERE state = 'deleted' AND deleted_ms > ?", (since,)
        ).fetchone()[0]
        recent += conn.execute(
            "SELECT count(*) FROM files WHERE state IN ('deleting', 'undeletable') AND deleted_ms > ?", (since,)
        ).fetchone()[0]
        self.budget.spend(min(recent, self.settings.max_deletions_per_hour))
        rows = conn.execute(
            f"SELECT {_COLS}, reason FROM files WHERE state = 'deleting' ORDER BY unix_ms, path"
        ).fetchall()
        interrupted = len(rows)
        rows += conn.execute(
            f"SELECT {_COLS}, reason FROM files WHERE state = 'undeletable' ORDER BY deleted_ms, path LIMIT ?",
            (self.settings.files_per_step,),
        ).fetchall()
        if rows:
            retried = len(rows) - interrupted
            log.info("finishing %d interrupted deletion(s), retrying %d undeletable", interrupted, retried)
            due = [_candidate(r[:-1], r[-1] or "max_age", now_ms) for r in rows]
            self._unlink_and_record(due, now_ms, mark=False)

    # ---- images ---------------------------------------------------------------------------------
    def newest_ms(self) -> int | None:
        return self.store._c().execute("SELECT max(unix_ms) FROM files WHERE state = 'present'").fetchone()[0]

    def step_images(self, now_ms: int) -> int:
        """Delete what is due now (at most files_per_step, within the hourly cap). Returns how many
        images were deleted."""
        s = self.settings
        cursor = self.store._c().execute(
            f"SELECT {_COLS} FROM files WHERE state = 'present' ORDER BY unix_ms, path LIMIT ?",
            (s.files_per_step * SCAN_FACTOR,),
        )
        plan = plan_images(
            s,
            now_ms=now_ms,
            newest_ms=self.newest_ms(),
            free_bytes=self.free(self.output_dir) if s.min_free_bytes > 0 else 0,
            oldest_first=(_candidate(r) for r in cursor),
            allowed=self.budget.left(),
            may_delete=self.may_delete,
        )
        cursor.close()
        gone = self._unlink_and_record(plan.due, now_ms) if plan.due else 0
        if plan.capped and not plan.floor_blocked:
            log.warning("retention at its cap of %d deletions an hour; the rest waits", s.max_deletions_per_hour)
        if s.min_free_bytes > 0:
            self._check_floor(plan.floor_blocked)
        return gone

    def _check_floor(self, blocked: str | None) -> None:
        free = self.free(self.output_dir)
        if free >= self.settings.min_free_bytes:
            self._disk_full_reported = False
            return
        if blocked is None or self._disk_full_reported:
            return  # more steps follow (or it was said already this episode)
        self._disk_full_reported = True
        message = (
            f"{self.output_dir}: {free} bytes free, below min_free_bytes {self.settings.min_free_bytes}, "
            f"and retention may not delete more: {blocked}; frames wait in the spool"
        )
        log.error("%s", message)
        self.report(ErrorCode.OUTPUT_DISK_FULL, message)

    def _unlink_and_record(self, due: list[Candidate], now_ms: int, mark: bool = True) -> int:
        """Mark `deleting` (unless already), unlink, then one transaction: the events of the deleted
        ones with their rows `deleted`, the others `undeletable`. Publishes the events; returns how
        many were deleted."""
        if mark:
            with self.store.transaction() as conn:
                conn.executemany(
                    "UPDATE files SET state = 'deleting', deleted_ms = ?, reason = ? WHERE path = ?",
                    [(now_ms, c.reason, c.path) for c in due],
                )
        self.budget.spend(len(due))  # an attempt counts, failed or not: no loop of retries
        gone: list[tuple[Candidate, int]] = []
        stuck: list[Candidate] = []
        for c in due:
            jxl = self.output_dir / c.path
            size = _on_disk(jxl) or c.bytes  # after a crash the files may be gone: the catalogued size
            try:
                _unlink(jxl)
                gone.append((c, size))
            except Undeletable as exc:
                stuck.append(c)
                self.failed += 1
                log.error("retention (%s): %s; kept, marked undeletable (capture %s)", c.reason, exc, c.capture_id)
                self.report(
                    ErrorCode.RETENTION_DELETE_FAILED,
                    f"{exc}; the image {c.path} stays on disk, marked undeletable, tried again at the next start",
                )
        events = [self._event(c, size, now_ms) for c, size in gone]
        with self.store.transaction() as conn:
            self.store.insert_events([row for _, row in events])
            conn.executemany("UPDATE files SET state = 'deleted' WHERE path = ?", [(c.path,) for c, _ in gone])
            conn.executemany(
                "UPDATE files SET state = 'undeletable', deleted_ms = ? WHERE path = ?",
                [(now_ms, c.path) for c in stuck],
            )
        for (c, _), (env, _) in zip(gone, events):
            self.deleted += 1
            log.info("retention (%s) deleted %s (capture %s)", c.reason, c.path, c.capture_id)
            self.publish(env)
        return len(gone)

    def _event(self, c: Candidate, size: int, now_ms: int) -> tuple[dict[str, Any], EventRow]:
        data: dict[str, Any] = {
            "label": c.label,
            "path": c.path,
            "capture_id": c.capture_id,
            "stored_event_id": c.event_id,
            "unix_ms": max(0, min(c.unix_ms, 253402300799999)),
            "bytes": size,
            "reason": c.reason,
            "age_s": c.age_s,
        }
        if c.sha256:
            data["sha256"] = c.sha256
        env = self.envelope(EventType.RETENTION_DELETED, data)
        topic = kind(EventType.RETENTION_DELETED).topic_for(self.rig)
        row = EventRow(
            env["id"], env["type"], env["source"], env["sequence"], env["time"], instant_ms(env["time"]),
            now_ms, topic, False, c.capture_id, json.dumps(env, separators=(",", ":")).encode(),
        )  # fmt: skip
        return env, row

    # ---- event store ----------------------------------------------------------------------------
    def step_events(self, now_ms: int) -> int:
        """Prune at most rows_per_step rows past their retention. Returns how many."""
        s = self.settings
        budget = s.rows_per_step
        removed = 0
        with self.store.transaction() as conn:
            for event_type, days in sorted(s.events_keep_days.items()):
                if budget <= 0 or days <= 0:
                    continue
                upto = self.prune_upto(event_type) if self.prune_upto is not None else 2**62
                cur = conn.execute(
                    "DELETE FROM events WHERE pos IN "
                    "(SELECT pos FROM events WHERE type = ? AND time_ms < ? AND pos <= ? ORDER BY time_ms LIMIT ?)",
                    (event_type, now_ms - int(days * DAY_MS), upto, budget),
                )
                removed += cur.rowcount
                budget -= cur.rowcount
            for table, key, source, where, days in (
                ("rejected", "pos", "rejected", "last_ms < ?", s.rejected_keep_days),
                ("gaps", "pos", "gaps", "detected_ms < ?", s.gaps_keep_days),
                # the catalog's memory of deleted files; on its partial index (the planner would walk
                # every deleted row on files_state_time when none is due yet)
                ("files", "rowid", "files INDEXED BY files_deleted", "state = 'deleted' AND deleted_ms < ?",
                 s.deleted_files_keep_days),
            ):  # fmt: skip
                if budget <= 0 or days <= 0:
                    continue
                cur = conn.execute(
                    f"DELETE FROM {table} WHERE {key} IN (SELECT {key} FROM {source} WHERE {where} LIMIT ?)",
                    (now_ms - int(days * DAY_MS), budget),
                )
                removed += cur.rowcount
                budget -= cur.rowcount
            removed += self.store.cap_rejected(s.rejected_max_bytes)
        if removed:
            self.pruned += removed
            self.store.after_prune()
            log.info("retention pruned %d event-store rows", removed)
        return removed

    def step(self, now_ms: int) -> tuple[int, int]:
        t0 = time.monotonic()
        images = self.step_images(now_ms)
        rows = self.step_events(now_ms)
        self.store.checkpoint()
        if images or rows:
            log.debug("retention step: %d images, %d rows in %.0f ms", images, rows, (time.monotonic() - t0) * 1000)
        return images, rows


def _unlink(jxl: Path) -> None:
    """The .jxl, thumbnail and sidecar; one already gone is fine, any other failure is Undeletable."""
    for p in _companions(jxl):
        try:
            os.unlink(p)
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise Undeletable(p, exc) from exc
