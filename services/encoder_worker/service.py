"""The encoder-worker shell: frame events and the spool in, durable .jxl files and stored events out.

Handlers run on paho's network thread, so they only check the event and queue the spool path. The
encoder thread claims a spool file, maps it, encodes it and closes the mapping; it hands the encoded
frame to the writer stage (stage.py), which writes it while the encoder thread goes on with the next
frame, and the writer hands the stored frame to the announcer stage, which announces it, waits for its
PUBACK and deletes the spool file while the writer writes the next one: one frame a stage at a time,
in order. The spool file is the durable copy of a
frame: it is deleted only after the .jxl and its CamEvent sidecar are durable (outbox.py) and the
stored event's PUBACK came back, so a crash anywhere means the frame is found stored (its sidecar) or
encoded again, never lost; the same envelope (same id) is announced again, so nothing doubles.
"""

from __future__ import annotations

import logging
import os
import re
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fgc_common.bus import Bus, BusOptions, Event
from fgc_common.bus_base import BusBase, acknowledged
from fgc_common.config import ServiceConfig
from fgc_common.credentials import Slot, claim_slot
from fgc_common.liveness import Pulse
from fgc_common.registry import ErrorCode, EventType

from . import outbox, spool
from .backlog import Backlog
from .config import EncoderWorkerSettings
from .encode import Encoded, EncodeError, EncoderSettings, encode_frame, encode_hashing, stored_event
from .files import Claim, list_spool, prune_rejected, remove_stale_temps
from .outbox import NameTaken, Stored, find_stored, nothing_stored_at, sha256, store_frame
from .stage import Stage

log = logging.getLogger("fgc.encoder_worker.service")

SERVICE = "encoder_worker"
SHARE_GROUP = "encoders"
STOP_JOIN_S = 10.0  # the frame being encoded may finish; one cut short stays in the spool for next time
SLOT_DIR = ".slots"  # in the spool (which every replica shares): locks of identities without a password file
STALE_TEMP_S = 300.0  # a temp .jxl this old belongs to a dead worker, not a sibling mid-write


@dataclass
class WriteJob:
    """One frame for the writer stage: encoded (store, announce, delete) or stored already (announce, delete).
    It owns the claim from submit on; the spool mapping is closed by then (`frame` holds the header only)."""

    claim: Claim
    key: str
    stored: Stored | None = None
    frame: spool.SpoolFrame | None = None
    enc: Encoded | None = None
    source_sha: str = ""


@dataclass(frozen=True)
class Refusal:
    """A frame the encoder thread gives up on for now: rejected for good, or retried after a backoff."""

    code: str
    message: str
    reject: bool
    extra: dict[str, Any] = field(default_factory=dict)


class BadFrameEvent(ValueError):
    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = str(code)  # a plain str also when given an ErrorCode member


def spool_file_for(data: dict, spool_dir: Path) -> Path:
    """The spool file a (schema-valid) frame event names, or BadFrameEvent when it points elsewhere."""
    expected = spool.file_name(data["capture_id"], data["label"])
    given = Path(os.path.realpath(data["spool_path"]))
    if given.parent != Path(os.path.realpath(spool_dir)):
        raise BadFrameEvent(
            ErrorCode.ENCODER_BAD_SPOOL_PATH,
            f"spool_path {data['spool_path']!r} is outside the spool directory {str(spool_dir)!r}",
        )
    if given.name != expected:
        raise BadFrameEvent(
            ErrorCode.ENCODER_BAD_SPOOL_PATH,
            f"spool_path {data['spool_path']!r} is not {expected!r} "
            f"for capture {data['capture_id']!r} of {data['label']!r}",
        )
    return given


def service_name(instance: str) -> str:
    """The bus name of one worker instance: its status topic, its envelope source."""
    return f"{SERVICE}_{re.sub(r'[^a-z0-9_]', '_', instance.lower())}"


def bus_options(cfg: ServiceConfig[EncoderWorkerSettings], instance: str) -> BusOptions:
    """A persistent session under a client id of its own per instance (see EncoderWorker)."""
    return BusOptions(
        persistent=True,
        session_expiry_s=cfg.service.session_expiry_s,
        client_id=f"fgc-{cfg.rig.name}-{SERVICE}-{instance}",
        status_extra={"instance": instance},
    )


class EncoderWorker:
    def __init__(
        self,
        cfg: ServiceConfig[EncoderWorkerSettings],
        *,
        bus: BusBase | None = None,
        clock: Callable[[], float] = time.monotonic,
        slot: Slot | None = None,
    ):
        self.cfg = cfg
        s = cfg.service
        self.settings = s
        self.spool_dir = Path(s.spool_dir).absolute()
        self.output_dir = Path(s.output_dir).absolute()
        self.encoder = EncoderSettings.from_config(s)
        self.clock = clock
        # the identity slot (build() claims it): the broker user encoder_worker_<instance>, unique among replicas
        self.slot = slot
        self.instance = slot.instance if slot is not None else s.instance_id
        # one client id per instance: the same instance resumes its persistent session after a restart.
        # One source and status topic per instance too: scaled workers must not share a sequence counter
        # (the recorder would see false gaps) nor overwrite each other's retained status / last will.
        self.service_name = service_name(self.instance)
        self.bus = bus or Bus(
            cfg.broker,
            cfg.rig.name,
            self.service_name,
            config_digest=cfg.digest,
            options=bus_options(cfg, self.instance),
        )
        self.backlog = Backlog(s.retry_initial_s, s.retry_max_s)
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stats = {"stored": 0, "rejected": 0, "gone": 0, "failed": 0}
        # spool key -> a frame whose files are durable but whose announcement failed: a retry only
        # announces again (spool files are never rewritten under the same name)
        self._written: dict[str, Stored] = {}
        self.pulse = Pulse()  # beaten by the encoder thread
        self.writer: Stage[WriteJob] = Stage(self._write, name="writer")
        # the announcement's round trip and the delete off the writer's path (a disk-bound frame then
        # costs its writes alone): (claim, spool key, the stored frame)
        self.announcer: Stage[tuple[Claim, str, Stored]] = Stage(self._announce_job, name="announcer")
        self._hasher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hash")  # see encode_hashing

    # ---- life ------------------------------------------------------------------------------
    def start(self) -> None:
        self.spool_dir.mkdir(parents=True, exist_ok=True)
        # resolved, so paths from events (resolved too) and from scans name a file the same way
        self.spool_dir = Path(os.path.realpath(self.spool_dir))
        remove_stale_temps(self.output_dir, STALE_TEMP_S)
        self.rescan(min_age_s=0.0)  # whatever a crash or a stopped rig left behind, oldest first
        self.bus.subscribe_event(EventType.CAMERA_FRAME, self._on_frame, share_group=SHARE_GROUP)
        self.bus.start(wait_s=5.0)
        self.announcer.start()
        self.writer.start()
        self._thread = threading.Thread(target=self._run, name="encoder", daemon=True)
        self._thread.start()
        log.info(
            "encoder worker %s: spool %s -> %s (%d waiting)",
            self.instance,
            self.spool_dir,
            self.output_dir,
            len(self.backlog),
        )

    def stop(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=STOP_JOIN_S)
        # the frame in the writer's hand is finished (its announcement waits publish_timeout_s at most);
        # one still running after that stays in the spool and is found stored or encoded at the next start
        if not self.writer.close(timeout=STOP_JOIN_S):
            log.warning("the writer did not finish within %.0fs", STOP_JOIN_S)
        if not self.announcer.close(timeout=STOP_JOIN_S):
            log.warning("the announcer did not finish within %.0fs", STOP_JOIN_S)
        self._hasher.shutdown(wait=False)
        self.bus.stop()
        if self.slot is not None:
            self.slot.release()

    # ---- input -----------------------------------------------------------------------------
    def _on_frame(self, ev: Event) -> None:
        try:
            path = spool_file_for(ev.data, self.spool_dir)
        except BadFrameEvent as exc:
            log.warning("rejected frame event on %s: %s", ev.topic, exc)
            self.bus.error(exc.code, str(exc), topic=ev.topic, input=ev.payload, capture_id=ev.data["capture_id"])
            return
        self._enqueue(path)

    def _enqueue(self, path: Path) -> None:
        with self._cond:
            if self.backlog.add(str(path), self.clock()):
                self._cond.notify_all()

    def rescan(self, min_age_s: float | None = None) -> int:
        """Queue spool files nobody announced to us (a lost event, a dead sibling's share). Returns how many."""
        age = self.settings.orphan_age_s if min_age_s is None else min_age_s
        now_wall = time.time()
        added = 0
        for entry in list_spool(self.spool_dir):
            if now_wall - entry.mtime >= age:
                with self._cond:
                    added += self.backlog.add(str(entry.path), self.clock())
        if added:
            log.info("spool scan queued %d frame(s)", added)
        return added

    # ---- the encoder thread ----------------------------------------------------------------
    def _run(self) -> None:
        next_scan = self.clock() + self.settings.rescan_s
        while not self._stop.is_set():
            self.pulse.beat()
            with self._cond:
                now = self.clock()
                key = self.backlog.pop(now)
                if key is None:
                    due = self.backlog.next_due()
                    wake = min(next_scan, due) if due is not None else next_scan
                    self._cond.wait(max(0.0, min(wake - now, 1.0)))
            if key is not None:
                try:
                    self._process(Path(key))
                except Exception:  # a bug must not stop the worker: keep the file, try again later
                    log.exception("unexpected failure on %s", key)
                    with self._cond:
                        self.stats["failed"] += 1
                        self.backlog.failed(key, self.clock())
            if self.clock() >= next_scan:
                try:
                    self.rescan()
                except OSError as exc:
                    log.warning("spool scan failed: %s", exc)
                next_scan = self.clock() + self.settings.rescan_s

    # The claim is released before the backlog hears the outcome: a retry that comes due at once must
    # find the file free (flock refuses a second claim in this process too), not take it for a sibling's.
    def _retry(self, claim: Claim, key: str) -> float:
        claim.release()
        with self._cond:
            self.stats["failed"] += 1
            return self.backlog.failed(key, self.clock())

    def _finish(self, claim: Claim | None, key: str, outcome: str) -> None:
        if claim is not None:
            claim.release()
        self._written.pop(key, None)
        with self._cond:
            self.stats[outcome] += 1
            self.backlog.done(key)

    def _process(self, path: Path) -> None:
        key = str(path)
        claim = Claim.take(path)
        if claim is None:  # encoded already (by us or a sibling), or a sibling is on it right now
            log.debug("%s gone or claimed by a sibling: nothing to do", path.name)
            self._finish(None, key, "gone")
            return
        handed = False
        try:
            job = self._prepare(claim, key)
            if job is not None:
                self.writer.submit(job)  # waits while the previous frame is being written
                handed = True
        finally:
            if not handed:
                claim.release()

    def _prepare(self, claim: Claim, key: str) -> WriteJob | None:
        """The job for the writer, or None when the frame was rejected or put back for a retry."""
        written = self._written.get(key)
        if written is not None and written.slot.jxl.exists():
            return WriteJob(claim, key, stored=written)
        name = claim.path.name
        try:
            with claim.mapped() as data:  # closed on leaving: nothing of the pixels outlives the encode
                outcome = self._encode_mapped(claim, key, data)
        except OSError as exc:
            delay = self._retry(claim, key)
            self.bus.error(ErrorCode.ENCODER_READ_FAILED, f"{name}: {exc}; retry in {delay:.0f}s")
            return None
        if isinstance(outcome, WriteJob):
            return outcome
        if outcome.reject:
            self._reject(claim, key, outcome.code, outcome.message, **outcome.extra)
        else:
            delay = self._retry(claim, key)
            self.bus.error(outcome.code, f"{outcome.message}; retry in {delay:.0f}s", **outcome.extra)
        return None

    def _encode_mapped(self, claim: Claim, key: str, data: memoryview) -> WriteJob | Refusal:
        """Parse and encode the mapped spool file. Errors come back as values, not exceptions: a
        traceback would keep a view of the mapping alive past its close."""
        name = claim.path.name
        try:
            frame = spool.parse(data, name)
        except spool.SpoolError as exc:
            return Refusal(exc.code, f"{name}: {exc}", reject=True)
        cid, label, unix_ms = frame.capture_id, frame.label, frame.header["unix_ms"]
        try:
            fresh = nothing_stored_at(self.output_dir, label, unix_ms)
        except OSError:  # an output directory that cannot be read: the write reports it
            fresh = False
        try:
            if fresh:  # the usual case: nothing under this name yet, so hash while encoding
                enc, source_sha = encode_hashing(frame, self.encoder, self._hasher)
            else:  # maybe stored before a crash or a lost PUBACK: the pixel hash tells before encoding
                source_sha = sha256(frame.pixels)
                before = self._find_stored(label, unix_ms, cid, source_sha)
                if before is not None:  # announce the same envelope again
                    log.info("%s %s already stored as %s: announcing it again", label, cid, before.slot.jxl.name)
                    self._written[key] = before
                    return WriteJob(claim, key, stored=before)
                enc = encode_frame(frame, self.encoder)
        except EncodeError as exc:
            return Refusal(ErrorCode.ENCODER_ENCODE_FAILED, f"{name}: {exc}", reject=True, extra={"capture_id": cid})
        except MemoryError as exc:
            message = f"{name}: out of memory ({exc})"
            return Refusal(ErrorCode.ENCODER_ENCODE_FAILED, message, reject=False, extra={"capture_id": cid})
        return WriteJob(claim, key, frame=frame.header_only(), enc=enc, source_sha=source_sha)

    def _find_stored(self, label: str, unix_ms: int, capture_id: str, source_sha: str) -> Stored | None:
        try:
            return find_stored(self.output_dir, label, unix_ms, capture_id, source_sha)
        except OSError:  # an output directory that cannot be read: the write reports it
            return None

    # ---- the writer stage ------------------------------------------------------------------
    def _write(self, job: WriteJob) -> None:
        handed = False
        try:
            stored = job.stored if job.stored is not None else self._store(job)
            if stored is not None:
                self.announcer.submit((job.claim, job.key, stored))  # waits while the previous one is announced
                handed = True
        except Exception:  # a bug, or the announcer closed at stop: keep the file, try again later
            log.exception("unexpected failure writing %s", job.key)
            self._retry(job.claim, job.key)
        finally:
            if not handed:
                job.claim.release()

    def _announce_job(self, job: tuple[Claim, str, Stored]) -> None:
        claim, key, stored = job
        try:
            self._announce_and_delete(claim, key, stored)
        except Exception:  # a bug must not stop the announcer: keep the file, announce again later
            log.exception("unexpected failure announcing %s", key)
            self._retry(claim, key)
        finally:
            claim.release()

    def _store(self, job: WriteJob) -> Stored | None:
        """Write the outbox of an encoded frame; None when it was rejected or put back for a retry."""
        claim, key, frame, enc, source_sha = job.claim, job.key, job.frame, job.enc, job.source_sha
        assert frame is not None and enc is not None
        name = claim.path.name
        cid, label, unix_ms = frame.capture_id, frame.label, frame.header["unix_ms"]

        def build(s: outbox.Slot, jxl_sha: str) -> dict:
            data = stored_event(
                frame, enc, str(s.jxl), str(s.thumb) if enc.thumbnail is not None else None, worker=self.instance
            )
            data.update(sha256=jxl_sha, source_sha256=source_sha, sidecar=str(s.sidecar))
            if s.suffix:
                data["name_suffix"] = s.suffix
            return self.bus.envelope(EventType.IMAGE_STORED, data)

        try:
            stored = store_frame(self.output_dir, label, unix_ms, cid, source_sha, enc.jxl, enc.thumbnail, build)
        except NameTaken as exc:
            self._reject(claim, key, ErrorCode.ENCODER_NAME_TAKEN, f"{name}: {exc}", capture_id=cid)
            return None
        except OSError as exc:
            delay = self._retry(claim, key)
            target = self.output_dir / label / f"{unix_ms}.jxl"
            log.error("cannot write %s: %s (frame kept, retry in %.1fs)", target, exc, delay)
            self.bus.error(
                ErrorCode.ENCODER_WRITE_FAILED,
                f"cannot write {target}: {exc}; frame kept in the spool, retry in {delay:.1f}s",
                capture_id=cid,
            )
            return None
        if stored.slot.suffix:
            taken = f"{label}/{unix_ms}.jxl"
            log.warning("%s is another capture's: %s %s stored as %s", taken, label, cid, stored.slot.jxl.name)
            self.bus.error(
                ErrorCode.ENCODER_NAME_TAKEN,
                f"{taken} is held by another capture (clock stepped back, replayed trigger or reused capture id): "
                f"capture {cid} stored as {label}/{stored.slot.jxl.name}, nothing overwritten",
                capture_id=cid,
            )
        self._written[key] = stored
        return stored

    def _announce_and_delete(self, claim: Claim, key: str, stored: Stored) -> None:
        data = stored.envelope.get("data", {})
        if not self._announce(stored):
            delay = self._retry(claim, key)
            log.warning(
                "no PUBACK for %s within %.1fs: frame kept, retry in %.1fs",
                data.get("capture_id"),
                self.settings.publish_timeout_s,
                delay,
            )
            return
        try:
            claim.delete()
        except FileNotFoundError:
            pass
        except OSError as exc:  # it will be found stored again and announced again: harmless
            log.warning("could not delete %s after storing it: %s", claim.path.name, exc)
        log.info(
            "stored %s %s -> %s (%d bytes, %.1f ms)",
            data.get("label"),
            data.get("capture_id"),
            data.get("path"),
            data.get("bytes", 0),
            data.get("encode_ms", 0.0),
        )
        self._finish(claim, key, "stored")

    def _announce(self, stored: Stored) -> bool:
        """Publish the sidecar's envelope, byte for byte, and wait for its PUBACK; False when it did not come."""
        timeout = self.settings.publish_timeout_s
        # no broker: give up quickly and let the backoff retry, so other frames still get encoded
        if not self.bus.connected.wait(min(timeout, 1.0)):
            return False
        topic = self.bus.topic(EventType.IMAGE_STORED, label=stored.envelope["data"]["label"])
        info = self.bus.publish_raw(topic, stored.payload, qos=1, wait_s=timeout)
        return acknowledged(info)

    def _reject(self, claim: Claim, key: str, code: str, message: str, **extra) -> None:
        try:
            target = claim.reject()
            message += f"; moved to {target}"
        except OSError as exc:  # keep it where it is; the next scan reports it again
            message += f"; could not move it aside ({exc})"
            log.error("%s", message)
            self.bus.error(code, message, **extra)
            self._retry(claim, key)
            return
        log.error("%s", message)
        self.bus.error(code, message, **extra)
        self._finish(claim, key, "rejected")
        self._bound_rejected()

    def _bound_rejected(self) -> None:
        s = self.settings
        try:
            dropped = prune_rejected(self.spool_dir, s.rejected_max_files, s.rejected_max_bytes)
        except OSError as exc:
            log.warning("cannot prune %s/rejected: %s", self.spool_dir, exc)
            return
        for name, size in dropped:
            message = (
                f"rejected/{name} ({size} bytes) deleted: rejected/ keeps at most {s.rejected_max_files} files "
                f"and {s.rejected_max_bytes} bytes, oldest first"
            )
            log.warning("%s", message)
            self.bus.error(ErrorCode.SPOOL_REJECTED_DROPPED, message)


def build(cfg: ServiceConfig[EncoderWorkerSettings], bus: BusBase | None = None) -> EncoderWorker:
    # each replica locks one broker user's password file (or, without one, a lock in the spool the
    # replicas share): a distinct, stable identity each (docs/security.md)
    slot_dir = Path(cfg.service.spool_dir).absolute() / SLOT_DIR
    slot = claim_slot(cfg.broker, SERVICE, slot_dir, instance=cfg.service.instance)
    return EncoderWorker(cfg, bus=bus, slot=slot)
