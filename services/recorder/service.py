"""The recorder's shell: subscribe to fgc/<rig>/# on a persistent session, commit in batches, ack after commit.

The network thread only enqueues; one writer thread classifies, commits a batch and then acknowledges
its QoS 1 messages (BusOptions(manual_ack=True)), in arrival order. A SIGKILL at any point therefore
loses nothing: what was not committed was not acked, and the broker redelivers it to the persistent
session on reconnect, where the duplicate ids of anything already committed are ignored.

Errors: consumers already publish fgc.error for invalid input on the topics they subscribe to; the
recorder sees every topic, so it reports only messages on topics no service consumes (everything it
rejects is kept in the `rejected` table either way) and its own storage failures.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from fgc_common.bus import Bus, BusOptions
from fgc_common.clock import unix_ms
from fgc_common.config import ServiceConfig
from fgc_common.liveness import Pulse
from fgc_common.registry import ErrorCode, EventType, rig_filter
from fgc_common.schemas import store as schema_store

from .batcher import Batcher
from .classify import EventRow, Received, RejectedRow, classify
from .config import RecorderSettings
from .gaps import Gap, GapTracker
from .store import EventStore

log = logging.getLogger("fgc.recorder.service")

SUMMARY_EVERY_MS = 60_000
RETRY_S = 1.0
STOP_JOIN_S = 10.0  # the writer commits what is queued; anything later is redelivered to the session
_STOP = object()


@dataclass
class Counters:
    stored: int = 0
    duplicates: int = 0
    rejected: int = 0
    gaps: int = 0
    batches: int = 0
    failures: int = 0


class Recorder:
    def __init__(self, cfg: ServiceConfig[RecorderSettings], clock: Callable[[], int] = unix_ms):
        self.cfg = cfg
        self.settings = cfg.service
        self.rig = cfg.rig.name
        self.clock = clock
        self.bus = Bus(
            cfg.broker,
            self.rig,
            "recorder",
            config_digest=cfg.digest,
            options=BusOptions(persistent=True, manual_ack=True, session_expiry_s=self.settings.session_expiry_s),
        )
        self.store = EventStore(self.settings.db_path, self.settings.synchronous)
        self.schemas = schema_store()
        self.queue: queue.Queue[Any] = queue.Queue(maxsize=self.settings.queue_max)
        self.counters = Counters()
        self.tracker = GapTracker(self.settings.gap_grace_ms)
        self._accepting = threading.Event()
        self._writer: threading.Thread | None = None
        self.pulse = Pulse()  # beaten by the writer thread

    # ---- life -----------------------------------------------------------------------------------
    def start(self) -> None:
        self.store.open()
        self.tracker = GapTracker(self.settings.gap_grace_ms, self.store.load_sources())
        self._accepting.set()
        self._writer = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._writer.start()
        self.bus.subscribe_raw(rig_filter(self.rig), self._on_message, qos=1)
        self.bus.start(wait_s=5)
        log.info("recording fgc/%s/# into %s (%d events so far)", self.rig, self.store.path, self.store.count())

    def stop(self) -> None:
        # drain and commit what arrived, ack it, then leave; anything later is redelivered next start
        self._accepting.clear()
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
        item = (msg, Received(topic, bytes(msg.payload), bool(msg.retain), self.clock()))
        while self._accepting.is_set():
            try:
                self.queue.put(item, timeout=0.5)  # a full queue pushes back on the socket
                return
            except queue.Full:
                log.warning("writer queue full (%d); holding the network thread", self.queue.maxsize)

    # ---- writer thread --------------------------------------------------------------------------
    def _run(self) -> None:
        batcher = Batcher(self.settings.batch_max, self.settings.batch_ms)
        batch: list[tuple[Any, Received]] = []
        next_summary = self.clock() + SUMMARY_EVERY_MS
        stopping = False
        while True:
            self.pulse.beat()
            try:
                item = self.queue.get(timeout=0.05 if batch else 0.5)
            except queue.Empty:
                item = None
            if item is _STOP:
                stopping = True
            elif item is not None:
                batch.append(item)
                batcher.add(self.clock())
            now = self.clock()
            if stopping:
                while True:  # take whatever is still queued
                    try:
                        extra = self.queue.get_nowait()
                    except queue.Empty:
                        break
                    if extra is not _STOP:
                        batch.append(extra)
                self._flush_until_done(batch)
                return
            if batcher.due(now, more_waiting=not self.queue.empty()) or (not batch and self._holes_due(now)):
                self._flush_until_done(batch)
                batch = []
                batcher.reset()
            if now >= next_summary:
                next_summary = now + SUMMARY_EVERY_MS
                log.info("recorder: %s", self.counters)

    def _holes_due(self, now: int) -> bool:
        deadline = self.tracker.next_deadline()
        return deadline is not None and deadline <= now

    def _flush_until_done(self, batch: list[tuple[Any, Received]]) -> None:
        failed = False
        while True:
            try:
                self.flush(batch)
                if failed:
                    log.info("storage works again")
                return
            except Exception as exc:  # disk full, I/O error: keep the batch un-acked and retry
                self.counters.failures += 1
                log.exception("commit of %d messages failed; retrying", len(batch))
                if not failed:
                    self.bus.error(ErrorCode.STORAGE_WRITE_FAILED, f"{type(exc).__name__}: {exc}")
                failed = True
                self.pulse.beat()  # alive, and saying so with the error events
                if not self._accepting.is_set():
                    return  # shutting down: the broker redelivers the un-acked batch
                time.sleep(RETRY_S)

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
            self.store.insert_gaps(gaps)
            self.store.save_sources(touched)
        self.tracker = tentative
        for msg, _ in batch:
            self.bus.ack(msg)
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
                self.bus.error(
                    r.code, f"{r.reason} (on a topic no fgc service consumes)", topic=r.topic, input=r.payload
                )


def build(cfg: ServiceConfig[RecorderSettings]) -> Recorder:
    return Recorder(cfg)
