"""Retention, owned by the recorder: it knows the catalog, and it is the only writer of the event store.

Images: oldest first, a file older than `image_max_age_days`, and while the output disk has less than
`min_free_bytes` free; only files whose CamEvent is in the catalog (the `files` table), so a frame
the catalog does not know yet is never deleted. Each deletion is an fgc.retention.deleted.v1 event,
stored with the files row marked `deleting` in one transaction before anything is unlinked (a crash
in between finishes the deletion at the next start), then `deleted`, then published.

Event store: rows of the types in `events_keep_days` older than that, `rejected` and `gaps` rows
older than theirs, a bounded number per step so ingestion never waits long; freed pages are reused
(and given back to the OS with incremental vacuum where the file has it), so the size stays flat.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import Field, field_validator

from fgc_common.config import Section
from fgc_common.registry import ErrorCode, EventType, kind
from fgc_common.schemas import instant_ms

from .classify import EventRow
from .store import EventStore

log = logging.getLogger("fgc.recorder.retention")

DAY_MS = 86_400_000


class RetentionSettings(Section):
    image_max_age_days: float = Field(0.0, ge=0, description="delete images older than this; 0 = no age limit")
    min_free_bytes: int = Field(0, ge=0, description="delete the oldest images while the output disk has less free")
    check_s: float = Field(30.0, gt=0, le=86400, description="how often retention looks")
    files_per_step: int = Field(50, ge=1, le=10_000, description="most images deleted in one step")
    rows_per_step: int = Field(5000, ge=100, le=1_000_000, description="most event rows pruned in one step")
    events_keep_days: dict[str, float] = Field(
        default_factory=lambda: {str(EventType.MOTOR_TELEMETRY): 7.0},
        description="event type -> days kept; types not listed (captures, errors, ...) are kept",
    )
    rejected_keep_days: float = Field(30.0, ge=0, description="days a rejected message is kept; 0 = forever")
    gaps_keep_days: float = Field(90.0, ge=0, description="days a gap row is kept; 0 = forever")
    deleted_files_keep_days: float = Field(
        90.0, ge=0, description="days the catalog remembers a file retention deleted; 0 = forever"
    )

    @field_validator("events_keep_days")
    @classmethod
    def _known_types(cls, v: dict[str, float]) -> dict[str, float]:
        from fgc_common.registry import BY_TYPE

        unknown = sorted(set(v) - set(BY_TYPE))
        if unknown:
            raise ValueError(f"unknown event type(s) {unknown}; known: {sorted(BY_TYPE)}")
        if any(days < 0 for days in v.values()):
            raise ValueError("days must be >= 0 (0 = kept)")
        return v


def free_bytes(path: Path) -> int:
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


@dataclass
class Candidate:
    path: str  # <label>/<name>.jxl
    label: str
    capture_id: str
    unix_ms: int
    bytes: int
    sha256: str | None
    event_id: str
    reason: str


def _candidate(row: tuple[Any, ...], reason: str) -> Candidate:
    """A row of the `cols` selected in candidates() (path ... event_id) and why it is deleted."""
    path, label, capture_id, unix_ms, size, sha256, event_id = row
    return Candidate(path, label, capture_id, unix_ms, size, sha256, event_id, reason)


def _companions(jxl: Path) -> list[Path]:
    stem = jxl.name.removesuffix(".jxl")
    return [jxl, jxl.with_name(f"{stem}.thumb.jpg"), jxl.with_name(f"{stem}.json")]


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
    # events only as far as the site holds them; the free-space floor is never gated
    may_delete: Callable[[Candidate], bool] | None = None
    prune_upto: Callable[[str], int] | None = None
    deleted: int = 0
    pruned: int = 0
    _disk_full_reported: bool = False

    # ---- images ---------------------------------------------------------------------------------
    def finish_interrupted(self) -> int:
        """Files a crash left half-deleted (the event is stored already): finish them."""
        rows = self.store._c().execute("SELECT path FROM files WHERE state = 'deleting'").fetchall()
        for (rel,) in rows:
            self._unlink(rel)
            with self.store.transaction() as conn:
                conn.execute("UPDATE files SET state = 'deleted' WHERE path = ?", (rel,))
        return len(rows)

    def candidates(self, now_ms: int) -> list[Candidate]:
        s = self.settings
        conn = self.store._c()
        cols = "path, label, capture_id, unix_ms, bytes, sha256, event_id"
        out: list[Candidate] = []
        if s.image_max_age_days > 0:
            cutoff = now_ms - int(s.image_max_age_days * DAY_MS)
            rows = conn.execute(
                f"SELECT {cols} FROM files WHERE state = 'present' AND unix_ms < ? ORDER BY unix_ms, path LIMIT ?",
                (cutoff, s.files_per_step),
            ).fetchall()
            aged = [_candidate(r, "max_age") for r in rows]
            out += [c for c in aged if self.may_delete is None or self.may_delete(c)]
        if s.min_free_bytes > 0 and len(out) < s.files_per_step:
            missing = s.min_free_bytes - self.free(self.output_dir) - sum(c.bytes for c in out)
            if missing > 0:
                taken = {c.path for c in out}
                for r in conn.execute(
                    f"SELECT {cols} FROM files WHERE state = 'present' ORDER BY unix_ms, path LIMIT ?",
                    (s.files_per_step * 2,),
                ):
                    if missing <= 0 or len(out) >= s.files_per_step:
                        break
                    if r[0] in taken:
                        continue
                    out.append(_candidate(r, "min_free"))
                    missing -= max(r[4], 1)
        return out

    def step_images(self, now_ms: int) -> int:
        """Delete what is due now (at most files_per_step). Returns how many images were deleted."""
        due = self.candidates(now_ms)
        if due:
            self._delete(due, now_ms)
        if self.settings.min_free_bytes > 0:
            self._check_floor(len(due))
        return len(due)

    def _check_floor(self, done: int) -> None:
        free = self.free(self.output_dir)
        if free >= self.settings.min_free_bytes:
            self._disk_full_reported = False
            return
        left = self.store._c().execute("SELECT count(*) FROM files WHERE state = 'present'").fetchone()[0]
        if left == 0 and not done and not self._disk_full_reported:
            self._disk_full_reported = True
            message = (
                f"{self.output_dir}: {free} bytes free, below min_free_bytes {self.settings.min_free_bytes}, "
                "and no catalogued image is left to delete; frames wait in the spool"
            )
            log.error("%s", message)
            self.report(ErrorCode.OUTPUT_DISK_FULL, message)

    def _event(self, c: Candidate, now_ms: int) -> tuple[dict[str, Any], EventRow]:
        size = 0
        for p in _companions(self.output_dir / c.path):
            try:
                size += p.stat().st_size
            except OSError:
                pass
        data: dict[str, Any] = {
            "label": c.label,
            "path": c.path,
            "capture_id": c.capture_id,
            "stored_event_id": c.event_id,
            "unix_ms": max(0, min(c.unix_ms, 253402300799999)),
            "bytes": size,
            "reason": c.reason,
            "age_s": max(0.0, (now_ms - c.unix_ms) / 1000.0),
        }
        if c.sha256:
            data["sha256"] = c.sha256
        env = self.envelope(EventType.RETENTION_DELETED, data)
        topic = kind(EventType.RETENTION_DELETED).topic_for(self.rig)
        row = EventRow(
            env["id"], env["type"], env["source"], env["sequence"], env["time"], instant_ms(env["time"]),
            now_ms, topic, False, c.capture_id, _dumps(env),
        )  # fmt: skip
        return env, row

    def _delete(self, due: list[Candidate], now_ms: int) -> None:
        events = [self._event(c, now_ms) for c in due]
        with self.store.transaction() as conn:  # the events and the intent first, durable together
            self.store.insert_events([row for _, row in events])
            conn.executemany(
                "UPDATE files SET state = 'deleting', deleted_ms = ?, reason = ? WHERE path = ?",
                [(now_ms, c.reason, c.path) for c in due],
            )
        gone = []
        for c in due:
            try:
                self._unlink(c.path)
                gone.append(c)
            except OSError:
                pass  # reported; stays 'deleting' and is finished at the next start
        with self.store.transaction() as conn:
            conn.executemany("UPDATE files SET state = 'deleted' WHERE path = ?", [(c.path,) for c in gone])
        for c, (env, _) in zip(due, events):
            if c in gone:
                self.deleted += 1
                log.info("retention (%s) deleted %s (capture %s)", c.reason, c.path, c.capture_id)
            self.publish(env)

    def _unlink(self, rel: str) -> None:
        for p in _companions(self.output_dir / rel):
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass
            except OSError as exc:
                self.report(ErrorCode.RETENTION_DELETE_FAILED, f"cannot delete {p}: {exc}")
                raise

    # ---- event store ----------------------------------------------------------------------------
    def step_events(self, now_ms: int) -> int:
        """Prune at most rows_per_step rows past their type's retention. Returns how many."""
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
            for table, column, days in (
                ("rejected", "last_ms", s.rejected_keep_days),
                ("gaps", "detected_ms", s.gaps_keep_days),
            ):
                if budget <= 0 or days <= 0:
                    continue
                cur = conn.execute(
                    f"DELETE FROM {table} WHERE pos IN (SELECT pos FROM {table} WHERE {column} < ? LIMIT ?)",
                    (now_ms - int(days * DAY_MS), budget),
                )
                removed += cur.rowcount
                budget -= cur.rowcount
        if removed:
            self.pruned += removed
            self.store._c().execute("PRAGMA incremental_vacuum(2000)").fetchall()  # no-op without auto_vacuum
            log.info("retention pruned %d event-store rows", removed)
        return removed

    def step(self, now_ms: int) -> tuple[int, int]:
        t0 = time.monotonic()
        images = self.step_images(now_ms)
        rows = self.step_events(now_ms)
        if images or rows:
            log.debug("retention step: %d images, %d rows in %.0f ms", images, rows, (time.monotonic() - t0) * 1000)
        return images, rows


def _dumps(env: dict[str, Any]) -> bytes:
    import json

    return json.dumps(env, separators=(",", ":")).encode()
