"""The recorder's shell: subscribe to fgc/<rig>/# on a persistent session, commit in batches, ack after commit.

The network thread only enqueues; one writer thread classifies, commits a batch and then acknowledges
its QoS 1 messages (BusOptions(manual_ack=True)), in arrival order. A SIGKILL at any point therefore
loses nothing: what was not committed was not acked, and the broker redelivers it to the persistent
session on reconnect, where the duplicate ids of anything already committed are ignored.

A batch that fails to commit is told apart by cause: a storage failure (disk full, database locked,
I/O error) keeps the whole batch un-acked and is retried; anything else is a message the database
will not take, so the batch is split in halves until that message stands alone, the good ones are
committed and acked, and the bad one goes to `rejected` (acked) with `recorder.unstorable`.

Errors: consumers already publish fgc.error for invalid input on the topics they subscribe to; the
recorder sees every topic, so it reports only messages on topics no service consumes (everything it
rejects is kept in the `rejected` table either way) and its own storage failures.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fgc_common.bus import Bus, BusOptions
from fgc_common.bus_base import BusBase
from fgc_common.clock import unix_ms
from fgc_common.config import ServiceConfig
from fgc_common.liveness import Pulse
from fgc_common.registry import ErrorCode, EventType, rig_filter
from fgc_common.schemas import store as schema_store
from fgc_common.uplink_gate import UploadGate, uplink_enabled

from .batcher import Batcher
from .classify import EventRow, Received, RejectedRow, classify, rejected_row
from .config import RecorderSettings
from .gaps import Gap, GapTracker
from .inbox import Empty, Full, Inbox
from .reconcile import Reconciler
from .retention import Retention
from .store import EventStore, StoreError

log = logging.getLogger("fgc.recorder.service")

SUMMARY_EVERY_MS = 60_000
RETRY_S = 1.0
STOP_JOIN_S = 10.0  # the writer commits what is queued; anything later is redelivered to the session
_STOP = object()

# a message the database refuses on its own (a value it cannot hold, a bug in a projection): split it out
_DATA_ERRORS = (
    sqlite3.IntegrityError,
    sqlite3.DataError,
    sqlite3.InterfaceError,
    sqlite3.ProgrammingError,
    OverflowError,
    ValueError,
    TypeError,
    KeyError,
    UnicodeError,
    RecursionError,
)


def storage_failure(exc: BaseException) -> bool:
    """True when the store itself failed (retry the batch, ack nothing); False when a message did."""
    if isinstance(exc, _DATA_ERRORS):
        return False
    return isinstance(exc, (sqlite3.OperationalError, sqlite3.DatabaseError, OSError, MemoryError, StoreError))


@dataclass
class Counters:
    stored: int = 0
    duplicates: int = 0
    rejected: int = 0
    gaps: int = 0
    batches: int = 0
    failures: int = 0
    unstorable: int = 0
    splits: int = 0


def bus_options(settings: RecorderSettings) -> BusOptions:
    """A persistent session that acks only what is committed."""
    return BusOptions(persistent=True, manual_ack=True, session_expiry_s=settings.session_expiry_s)


class Recorder:
    def __init__(
        self,
        cfg: ServiceConfig[RecorderSettings],
        clock: Callable[[], int] = unix_ms,
        *,
        bus: BusBase | None = None,
    ):
        self.cfg = cfg
        self.settings = cfg.service
        self.rig = cfg.rig.name
        self.clock = clock
        self.bus = bus or Bus(
            cfg.broker, self.rig, "recorder", config_digest=cfg.digest, options=bus_options(self.settings)
        )
        self.store = EventStore(
            self.settings.db_path,
            self.settings.synchronous,
            self.settings.busy_timeout_s,
            rejected_prefix_bytes=self.settings.rejected_prefix_bytes,
            wal_max_bytes=self.settings.wal_max_bytes,
        )
        self.schemas = schema_store()
        self.queue = Inbox(self.settings.queue_max, self.settings.queue_max_bytes, on_full=self._inbox_full)
        self.counters = Counters()
        self.tracker = GapTracker(self.settings.gap_grace_ms, max_sources=self.settings.max_sources)
        self._accepting = threading.Event()
        self._writer: threading.Thread | None = None
        self._stop = threading.Event()
        self.reconciler = Reconciler(
            Path(self.settings.output_dir), Path(self.settings.db_path), self.rig, self._deliver_reconciled, clock
        )
        self._reconcile_thread: threading.Thread | None = None
        self.retention = Retention(
            self.settings.retention,
            self.store,
            Path(self.settings.output_dir),
            self.rig,
            self.bus.envelope,
            self._publish_retention,
            self.bus.error,
        )
        self._uplink = uplink_enabled(cfg.path)  # retention waits for the site (fgc_common.uplink_gate)
        self.pulse = Pulse()  # beaten by the writer thread

    # ---- life -----------------------------------------------------------------------------------
    def start(self) -> None:
        self.store.open()
        if self._uplink:
            gate = UploadGate(self.store._c())
            self.retention.may_delete, self.retention.prune_upto = gate.may_delete, gate.prune_limit
        self.tracker = GapTracker(
            self.settings.gap_grace_ms, self.store.load_sources(), max_sources=self.settings.max_sources
        )
        self._accepting.set()
        self.bus.subscribe_raw(rig_filter(self.rig), self._on_message, qos=1)
        self.bus.start(wait_s=5)
        # after the bus (a file it cannot delete is reported there), before the writer takes the store
        try:
            self.retention.start(self.clock())
        except Exception as exc:  # a full or locked database: the next retention step tries again
            log.warning("retention could not finish its interrupted deletions: %s: %s", type(exc).__name__, exc)
        self._writer = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._writer.start()
        self.reconciler.load_known()
        self._reconcile_thread = threading.Thread(target=self._reconcile, name="recorder-reconcile", daemon=True)
        self._reconcile_thread.start()
        log.info("recording fgc/%s/# into %s (%d events so far)", self.rig, self.store.path, self.store.count())

    def stop(self) -> None:
        # drain and commit what arrived, ack it, then leave; anything later is redelivered next start
        self._accepting.clear()
        self._stop.set()
        if self._reconcile_thread is not None:
            self._reconcile_thread.join(10)
            self._reconcile_thread = None
        if self._writer is not None:
            self.queue.put(_STOP)
            self._writer.join(STOP_JOIN_S)
            self._writer = None
        self.bus.stop()
        self.store.close()
        log.info("stopped: %s", self.counters)

    # ---- network thread -------------------------------------------------------------------------
    def _on_message(self, msg) -> None:
        if not self._accepting.is_set():
            return  # not acked: the broker redelivers it to the next session
        try:
            topic = msg.topic
        except UnicodeDecodeError:  # the broker refuses such topics; never crash on one anyway
            topic = "(invalid utf-8 topic)"
        payload = bytes(msg.payload)
        item = (msg, Received(topic, payload, bool(msg.retain), self.clock()))
        while self._accepting.is_set():
            try:
                self.queue.put(item, len(payload) + len(topic), timeout=0.5)  # a full inbox pushes back on the socket
                return
            except Full:
                pass

    def _retention_step(self, now: int) -> bool:
        """One bounded retention step between batches; True when it did a full step (more may be due)."""
        try:
            images, rows = self.retention.step(now)
        except Exception as exc:  # a full or locked database: retried at the next check, nothing lost
            log.warning("retention step failed: %s: %s", type(exc).__name__, exc)
            return False
        r = self.settings.retention
        return images >= r.files_per_step or rows >= r.rows_per_step

    def _publish_retention(self, env: dict) -> None:
        try:
            self.bus.publish_envelope(self.bus.topic(EventType.RETENTION_DELETED), env, qos=1)
        except Exception as exc:  # stored already; the bus copy is a notice
            log.warning("could not publish %s: %s", env["type"], exc)

    # ---- reconcile thread -----------------------------------------------------------------------
    def _reconcile(self) -> None:
        """At start and every reconcile_s: sidecars in the output directory into the writer's inbox."""
        while not self._stop.is_set():
            try:
                self.reconciler.scan(self._stop)
            except Exception:  # a scan bug must not stop the recorder; the next pass tries again
                log.exception("reconcile pass failed")
            if not self.settings.reconcile_s or self._stop.wait(self.settings.reconcile_s):
                return

    def _deliver_reconciled(self, received: Received) -> None:
        while self._accepting.is_set():
            try:
                self.queue.put((None, received), len(received.payload), timeout=0.5)
                return
            except Full:
                pass

    def _inbox_full(self, items: int, size: int) -> None:
        log.warning("writer queue full (%d messages, %d bytes): holding the network thread", items, size)
        self.bus.error(
            ErrorCode.RECORDER_QUEUE_FULL,
            f"writer queue at its bound ({items} messages, {size} bytes of "
            f"{self.settings.queue_max} / {self.settings.queue_max_bytes}); the broker holds the rest un-acked",
        )

    # ---- writer thread --------------------------------------------------------------------------
    def _run(self) -> None:
        batcher = Batcher(self.settings.batch_max, self.settings.batch_ms)
        batch: list[tuple[Any, Received]] = []
        next_summary = self.clock() + SUMMARY_EVERY_MS
        next_retention = self.clock()
        stopping = False
        while True:
            self.pulse.beat()
            try:  # everything waiting, up to a full batch, in one take
                items = self.queue.get_many(self.settings.batch_max - len(batch), timeout=0.05 if batch else 0.5)
            except Empty:
                items = []
            now = self.clock()
            for item in items:
                if item is _STOP:
                    stopping = True
                else:  # (a message that raced the stop is still taken: it was not acked yet)
                    batch.append(item)
                    batcher.add(now)
            if stopping:
                while True:  # take whatever is still queued
                    try:
                        extra = self.queue.get_nowait()
                    except Empty:
                        break
                    if extra is not _STOP:
                        batch.append(extra)
                self._flush_until_done(batch)
                return
            if batcher.due(now, more_waiting=not self.queue.empty()) or (not batch and self._holes_due(now)):
                self._flush_until_done(batch)
                batch = []
                batcher.reset()
            if now >= next_retention and not batch:
                next_retention = now + int(self.settings.retention.check_s * 1000)
                if self._retention_step(now):
                    next_retention = now  # more is due: the next step right after the next batch
            if now >= next_summary:
                next_summary = now + SUMMARY_EVERY_MS
                log.info("recorder: %s", self.counters)

    def _holes_due(self, now: int) -> bool:
        deadline = self.tracker.next_deadline()
        return deadline is not None and deadline <= now

    def _flush_until_done(self, batch: list[tuple[Any, Received]]) -> None:
        """Commit every message of batch, in order, each acked exactly once after its commit."""
        pending = [batch] if batch else [[]]  # chunks still to commit, in arrival order
        failed = False
        while pending:
            chunk = pending[0]
            try:
                self.flush(chunk)
                pending.pop(0)
                if failed:
                    log.info("storage works again")
                    failed = False
            except Exception as exc:
                if storage_failure(exc):  # disk full, locked, I/O error: keep it un-acked and retry
                    self.counters.failures += 1
                    log.error("commit of %d messages failed (%s: %s); retrying", len(chunk), type(exc).__name__, exc)
                    if not failed:
                        self.bus.error(ErrorCode.STORAGE_WRITE_FAILED, f"{type(exc).__name__}: {exc}")
                    failed = True
                    self.pulse.beat()  # alive, and saying so with the error events
                    if not self._accepting.is_set():
                        return  # shutting down: the broker redelivers what is un-acked
                    time.sleep(RETRY_S)
                elif len(chunk) > 1:  # one message in there is bad: halve until it stands alone
                    self.counters.splits += 1
                    log.warning("commit of %d messages failed (%s: %s); splitting", len(chunk), type(exc).__name__, exc)
                    mid = len(chunk) // 2
                    pending[0:1] = [chunk[:mid], chunk[mid:]]
                else:
                    self._store_unstorable(chunk[0] if chunk else None, exc)
                    pending.pop(0)

    def _store_unstorable(self, item: tuple[Any, Received] | None, exc: BaseException) -> None:
        """The message the database refused: into `rejected` (acked), reported; the rest goes on."""
        if item is None:  # an empty flush (holes expiring) that failed on its own: a bug, logged
            log.error("flush without messages failed: %s: %s", type(exc).__name__, exc)
            return
        msg, received = item
        reason = f"the event database refused it: {type(exc).__name__}: {exc}"
        row = rejected_row(received, ErrorCode.RECORDER_UNSTORABLE, reason, self.rig)
        try:
            with self.store.transaction():
                self.store.insert_rejected([row])
        except Exception as exc2:
            if storage_failure(exc2):
                raise
            log.error("could not keep %s in rejected either (%s); acked: %r", row.topic, exc2, row.payload[:200])
        if msg is not None:
            self.bus.ack(msg)
        self.counters.unstorable += 1
        log.error("%s on %s: %s", ErrorCode.RECORDER_UNSTORABLE, row.topic, reason)
        self.bus.error(ErrorCode.RECORDER_UNSTORABLE, reason, topic=row.topic, input=row.payload)

    def flush(self, batch: list[tuple[Any, Received]]) -> None:
        """Commit one batch, then ack it, then publish what it revealed."""
        now = self.clock()
        rows = [classify(r, self.schemas, self.rig) for _, r in batch]
        events = [r for r in rows if isinstance(r, EventRow)]
        bad = [r for r in rows if isinstance(r, RejectedRow)]
        tentative = self.tracker.clone()  # becomes the tracker only if the transaction commits
        gaps: list[Gap] = []
        touched: dict[str, int] = {}
        with self.store.transaction():
            new = self.store.insert_events(events)
            new_bad = self.store.insert_rejected(bad)
            if new_bad:
                self.store.cap_rejected(self.settings.retention.rejected_max_bytes)
            for row in new:
                if row.retained:
                    # from the broker's retained store: its place in the source's stream is unknown
                    # (a retained state may be far older or newer than the live events around it)
                    continue
                gaps += tentative.observe(row.source, row.sequence, now)
                last = tentative.last(row.source)
                if last is not None:
                    touched[row.source] = last
            gaps += tentative.expire(now)
            evicted = tentative.take_evicted()
            self.store.insert_gaps(gaps)
            self.store.save_sources({k: v for k, v in touched.items() if k not in evicted})
            self.store.forget_sources(evicted)
        self.tracker = tentative
        for msg, _ in batch:
            if msg is not None:  # None: reconciled from a sidecar, nothing to ack
                self.bus.ack(msg)
        try:  # after the acks nothing may raise, or a retry would ack the same messages twice
            self._after_commit(batch, events, bad, new, new_bad, gaps, evicted)
        except Exception:
            log.exception("reporting after a commit failed")

    def _after_commit(self, batch, events, bad, new, new_bad, gaps, evicted) -> None:
        if evicted:
            log.warning("gap tracker over %d sources: forgot %d", self.settings.max_sources, len(evicted))
            self.bus.error(
                ErrorCode.RECORDER_SOURCES_EVICTED,
                f"more than {self.settings.max_sources} sources: forgot the least recently seen "
                f"({', '.join(sorted(evicted)[:5])}{', ...' if len(evicted) > 5 else ''})",
            )
        c = self.counters
        c.stored += len(new)
        c.duplicates += len(events) - len(new)
        c.rejected += len(bad)
        c.gaps += len(gaps)
        c.batches += 1
        if batch:
            log.debug("committed %d (%d new, %d rejected, %d gaps)", len(batch), len(new), len(bad), len(gaps))
        for g in gaps:
            log.warning("gap: %s skipped %d from %d (got %d)", g.source, g.missing, g.expected, g.received)
            self.bus.publish(
                EventType.RECORDER_GAP,
                {"source": g.source, "expected": g.expected, "received": g.received, "missing": g.missing},
            )
        self._report_unowned(new_bad)

    def _report_unowned(self, new_bad: list[RejectedRow]) -> None:
        for r in new_bad:
            if not r.owned_topic:
                self.bus.error(r.code, f"{r.reason} (no other service reports it)", topic=r.topic, input=r.payload)


def build(cfg: ServiceConfig[RecorderSettings], bus: BusBase | None = None) -> Recorder:
    return Recorder(cfg, bus=bus)
