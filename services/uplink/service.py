"""The uplink's shell: the event outbox to the site's PostgreSQL, the images to its S3 store, state on the bus.

Two worker threads, one a link, each doing one bounded step at a time (`step_events`, `step_images`:
one batch, or one object) so a pause, a stop or a link failure takes effect between steps and never
halfway through one; the shell tests call the steps directly (threaded=False) with in-memory links.
What the site holds is the site's word: the events link reads the site's cursors at every connect,
and a batch whose commit answer was lost is simply sent again (the site drops the copies by key).
An object counts once the store confirmed its checksum; its fgc.uplink.uploaded.v1 event is written
to the uplink's own state first and then announced until the broker acknowledges it.
"""

from __future__ import annotations

import hashlib
import logging
import shutil
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, as_completed, wait
from pathlib import Path
from typing import Any

import psycopg

from fgc_common.bus import Bus, BusOptions
from fgc_common.bus_base import BusBase, Event, PublishInfo, Rejection, acknowledged
from fgc_common.clock import unix_ms
from fgc_common.config import ConfigError, ServiceConfig, load_config
from fgc_common.envelope import expired_reason
from fgc_common.liveness import Pulse
from fgc_common.registry import ErrorCode, EventType, kind
from fgc_common.site_registry import LANE_EVENTS, LANE_TELEMETRY, LANES, MAX_OBJECT_BYTES

from .config import UplinkSettings
from .core import (
    Image,
    Lag,
    StoreRow,
    Upload,
    batch_bytes,
    next_lane,
    next_uploads,
    state_data,
    uplink_request,
)
from .links import Link
from .metrics import Metrics
from .pacing import Backoff, TokenBucket
from .pg_link import LINK_ERRORS, PgLink
from .s3_link import LinkDown, S3Uplink
from .stores import Stores
from .transitions import LinkState, LinkTrigger

log = logging.getLogger("fgc.uplink.service")

CONTROL_MAX_AGE_MS = (kind(EventType.CONTROL_SET).expiry_s or 0) * 1000
IMAGES_LOOKAHEAD = 64  # images read from the catalog to choose the next object from
IDLE_STATE_S = 60.0  # a caught-up uplink's state event, at most this often
SIGNIFICANT = ("paused", "links", "reason")  # a change of these is published at once


def _caught_up(data: dict[str, Any]) -> bool:
    """Nothing unsent but (at most) the last state event itself."""
    lag = data["lag"]
    return bool(lag["events"] <= 1 and lag["telemetry"] == 0 and lag["images"] == 0)


class Uplink:
    def __init__(
        self,
        cfg: ServiceConfig[UplinkSettings],
        *,
        bus: BusBase | None = None,
        pg: Any = None,
        s3: Any = None,
        clock: Callable[[], float] = time.monotonic,
        wall_ms: Callable[[], int] = unix_ms,
        sleep: Callable[[float], None] | None = None,
        threaded: bool = True,
        store_path: str | None = None,
        output_dir: str | None = None,
    ):
        self.cfg = cfg
        s = self.settings = cfg.service
        self.rig = cfg.rig.name
        self.clock, self.wall_ms, self.threaded = clock, wall_ms, threaded
        self.bus = bus or Bus(
            cfg.broker, self.rig, "uplink", config_digest=cfg.digest, options=BusOptions(persistent=False)
        )
        self.stores = Stores(store_path or s.db_path, s.state_path)
        self.output_dir = Path(output_dir or s.output_dir)
        self.pg = pg or PgLink(s.postgres, self.rig, s.ca_file)
        self.s3 = s3 or S3Uplink(s.s3, s.ca_file)
        self.links = {
            "postgres": Link("postgres", Backoff(s.retry_initial_s, s.retry_max_s)),
            "s3": Link("s3", Backoff(s.retry_initial_s, s.retry_max_s)),
        }
        self.bucket = TokenBucket(float(s.bandwidth_bytes_s), float(s.burst_bytes))
        self._bucket_lock = threading.Lock()
        self.cursors: dict[str, int] = dict.fromkeys(LANES, 0)
        self.shipped = {"events": 0, "duplicates": 0, "objects": 0, "bytes": 0}
        self.paused = False
        self.metrics = Metrics()
        self.pulse = Pulse()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._sleep: Callable[[float], object] = sleep or self._stop.wait
        self._threads: list[threading.Thread] = []
        self._pending: list[tuple[PublishInfo, str, str, str]] = []  # (info, table, stored_event_id, part)
        self._state_lock = threading.Lock()
        self._last_state: dict[str, Any] | None = None
        self._last_state_at = -1e18
        self._metrics_server: Any = None
        self._executor: ThreadPoolExecutor | None = None
        self._inflight: dict[tuple[str, str], Future[None]] = {}  # (stored_event_id, part) -> its PUT
        self._reader: ThreadPoolExecutor | None = None  # reads the next batch while one ships
        self._ahead: tuple[str, int, Future[tuple[list[StoreRow], bytes]]] | None = None
        self._count_lock = threading.Lock()
        if s.start_paused:
            self._pause()

    # ---- life -------------------------------------------------------------------------------------
    def start(self) -> None:
        self.stores.open()
        self.bus.subscribe_event(EventType.CONTROL_SET, self._on_control, on_invalid=self._on_invalid_control)
        self.bus.start(wait_s=5)
        self._announce_unannounced()
        if self.settings.metrics_port:
            from prometheus_client import start_http_server

            self._metrics_server = start_http_server(
                self.settings.metrics_port, self.settings.metrics_host, registry=self.metrics.registry
            )
        self.publish_state(force=True)
        if self.threaded:
            for name, step in (("events", self.step_events), ("images", self.step_images)):
                t = threading.Thread(target=self._loop, args=(step,), name=f"uplink-{name}", daemon=True)
                t.start()
                self._threads.append(t)
            t = threading.Thread(target=self._status_loop, name="uplink-status", daemon=True)
            t.start()
            self._threads.append(t)
        log.info("uplink of %s to site %s (store %s)", self.rig, self.settings.site, self.stores.store_path)

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        for t in self._threads:
            t.join(30)
        self._threads = []
        for link in self.links.values():
            if link.state != LinkState.STOPPED:
                link.fire(LinkTrigger.STOP)
        try:
            self.publish_state(force=True)
        except Exception:
            log.exception("final state")
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
        if self._reader is not None:
            self._reader.shutdown(wait=True)
        self.pg.close()
        self.bus.stop()
        self.stores.close()
        if self._metrics_server is not None:
            server, _thread = self._metrics_server
            server.shutdown()
            server.server_close()  # shutdown() only ends serve_forever: the listening socket stays open

    def _loop(self, step: Callable[[], bool]) -> None:
        while not self._stop.is_set():
            self.pulse.beat()
            try:
                busy = step()
            except Exception:  # a bug must not end the thread: logged, retried after a pause
                log.exception("uplink step failed")
                busy = False
            if not busy:
                self._wake.wait(self.settings.poll_s)
                self._wake.clear()

    def _status_loop(self) -> None:
        while not self._stop.wait(min(1.0, self.settings.status_s)):
            self.pulse.beat()
            try:
                self.check_announced()
                self.publish_state()
            except Exception:
                log.exception("state event failed")

    # ---- pacing -----------------------------------------------------------------------------------
    def _pace(self, nbytes: int) -> None:
        with self._bucket_lock:
            wait = self.bucket.take(nbytes, self.clock())
        if wait > 0:
            self._sleep(wait)

    # ---- links ------------------------------------------------------------------------------------
    def _usable(self, link: Link) -> bool:
        if self._stop.is_set() or link.state in (LinkState.PAUSED, LinkState.STOPPED):
            return False
        return link.due(self.clock())

    def _failed(self, link: Link, exc: BaseException | str) -> None:
        reason = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}".strip()
        if link.state in (LinkState.CONNECTING, LinkState.UP):
            link.failed(reason[:500], self.clock())
        log.warning("%s link failed: %s (retry in %.1f s)", link.name, reason, max(0, link.retry_at - self.clock()))
        if not link.reported:
            link.reported = True
            self.bus.error(ErrorCode.UPLINK_LINK_DOWN, f"site {link.name}: {reason}")
        self.publish_state(force=True)

    def _connected(self, link: Link) -> None:
        if link.up():
            self.publish_state(force=True)

    # ---- events -----------------------------------------------------------------------------------
    def step_events(self) -> bool:
        """One batch of one lane to the site, in one transaction. True when something was shipped."""
        link = self.links["postgres"]
        if not self._usable(link):
            return False
        if link.state == LinkState.CONNECTING:
            try:
                self.cursors = self.pg.connect()
            except LINK_ERRORS as exc:
                self._failed(link, exc)
                return False
            except psycopg.Error as exc:  # rights, a schema the site does not have yet: said, and retried
                self._refused(link, f"connect: {exc}")
                return False
            self._connected(link)
        if not self.stores.has_store():
            return False
        lane = next_lane({ln: self.stores.pending(ln, self.cursors[ln]) for ln in LANES})
        if lane is None:
            return False
        rows, block = self._batch(lane, self.cursors[lane])
        size = batch_bytes(rows)
        self._pace(size)
        # the next batch of this lane is read and made COPY rows while this one ships and commits (the
        # link idles only for what is left of the site's ingest, not for our SQLite read and conversion)
        self._prefetch(lane, rows[-1].pos)
        try:
            new = self.pg.ship(lane, rows, block)
        except LINK_ERRORS as exc:
            self.pg.close()
            self._failed(link, exc)
            return False
        except psycopg.Error as exc:
            self.pg.close()
            self._refused(link, f"batch of {len(rows)} {lane} events: {exc}")
            return False
        self.cursors[lane] = rows[-1].pos
        self.shipped["events"] += new
        self.shipped["duplicates"] += len(rows) - new
        self.shipped["bytes"] += size
        return True

    def _read_batch(self, lane: str, after: int) -> tuple[list[StoreRow], bytes]:
        rows = self.stores.batch(lane, after, self.settings.batch_max, self.settings.batch_max_bytes)
        return rows, self.pg.stage(rows)

    def _batch(self, lane: str, after: int) -> tuple[list[StoreRow], bytes]:
        """The batch of `lane` after store position `after`: the one read ahead when it is that one (the
        store only grows at its end, so a batch read earlier is still the start of what follows `after`)."""
        ahead, self._ahead = self._ahead, None
        if ahead is not None and ahead[:2] == (lane, after):
            try:
                rows, block = ahead[2].result()
                if rows:
                    return rows, block
            except Exception:
                log.exception("reading ahead failed; reading again")
        return self._read_batch(lane, after)

    def _prefetch(self, lane: str, after: int) -> None:
        if self._reader is None:
            self._reader = ThreadPoolExecutor(1, thread_name_prefix="uplink-read")
        self._ahead = (lane, after, self._reader.submit(self._read_batch, lane, after))

    def _refused(self, link: Link, message: str) -> None:
        """Not the link's fault but not ours to fix either (the site's rights or schema): reported as
        uplink.refused and retried after the backoff, since an operator at the site can fix it."""
        if link.state in (LinkState.CONNECTING, LinkState.UP):
            link.failed(message[:500], self.clock())
        log.error("site refused: %s", message)
        if not link.reported:
            link.reported = True
            self.bus.error(ErrorCode.UPLINK_REFUSED, message)
        self.publish_state(force=True)

    # ---- images -----------------------------------------------------------------------------------
    def step_images(self) -> bool:
        """One object to the store (or one report of images retention deleted unsent). True when busy."""
        link = self.links["s3"]
        if not self._usable(link):
            return False
        if not self.stores.has_store():
            return False
        if self._report_unsent():
            return True
        if link.state == LinkState.CONNECTING:
            try:
                self.s3.probe()
            except LinkDown as exc:
                self._failed(link, exc)
                return False
            except Exception as exc:
                self._refused(link, f"S3: {exc}")
                return False
            self._connected(link)
        down = self._reap()
        if down is not None:
            self._failed(link, down)
            return False
        workers = self.settings.upload_concurrency
        # twice the pool: a worker that ends a PUT starts the next one queued at once (not after this thread
        # has woken up and read the catalog); a pause or a stop cancels what has not started
        room = (workers if workers == 1 else 2 * workers) - len(self._inflight)
        todo = self._choose(room) if room > 0 else []
        if workers == 1:  # one object a step, here and now (the shell tests step through it)
            if not todo:
                return False
            down = _wait_all([_done(lambda: self._upload(todo[0].image, todo[0].part))])
            if down is not None:
                self._failed(link, down)
                return False
            return True
        # `workers` PUTs running all the time: a step tops the pool up and returns when one has ended,
        # so the link never waits for the slowest of a round (the images chosen in order still: thumbnails
        # first); a pause or a stop only stops new PUTs, those in flight end by themselves
        for u in todo:
            self._inflight[(u.image.stored_event_id, u.part)] = self._pool().submit(self._upload, u.image, u.part)
        if not self._inflight:
            return False
        wait(list(self._inflight.values()), timeout=self.settings.poll_s, return_when=FIRST_COMPLETED)
        return True

    def _choose(self, n: int) -> list[Upload]:
        """The next n objects to upload, none of those in flight."""
        newest = self.stores.images(newest_first=True, limit=IMAGES_LOOKAHEAD, missing="thumb")
        oldest = self.stores.images(newest_first=False, limit=IMAGES_LOOKAHEAD, missing="body")
        ids = list({i.stored_event_id for i in newest + oldest})
        return next_uploads(newest, oldest, self.stores.settled(ids) | set(self._inflight), n)

    def _reap(self) -> LinkDown | None:
        """The PUTs in flight that ended: forgotten; the first LinkDown among them (any other failure is raised)."""
        ended = [k for k, f in self._inflight.items() if f.done()]
        down = _wait_all([self._inflight.pop(k) for k in ended]) if ended else None
        if down is not None and self._inflight:
            # the others fail too (or land) before the link counts as down: none of them is left to fail
            # after the link is back, which would take it down again for an outage already over
            rest = list(self._inflight.values())
            self._inflight.clear()
            _wait_all(rest)
        return down

    def _pool(self) -> ThreadPoolExecutor:
        if self._executor is None:
            self._executor = ThreadPoolExecutor(self.settings.upload_concurrency, thread_name_prefix="uplink-put")
        return self._executor

    def _upload(self, image: Image, part: str) -> None:
        key = image.key(self.rig, part)
        path = self.output_dir / image.rel(part)
        try:
            body = path.read_bytes()
        except OSError as exc:
            self.stores.record(image, part, key, 0, None, "missing", None)
            self.bus.error(ErrorCode.UPLINK_FILE_MISSING, f"{image.rel(part)} of capture {image.capture_id}: {exc}")
            return
        if len(body) > MAX_OBJECT_BYTES:
            self.stores.record(image, part, key, len(body), None, "refused", None)
            self.bus.error(ErrorCode.UPLINK_REFUSED, f"{image.rel(part)}: {len(body)} bytes, over single-part PUT")
            return
        # the image's checksum is its CamEvent's: bytes changed on disk since are refused by the store
        sha = image.sha256 if part == "jxl" and image.sha256 else hashlib.sha256(body).hexdigest()
        self._pace(len(body))
        result = self.s3.put(key, body, sha, part)
        with self._count_lock:
            self.shipped["bytes"] += len(body)
        if result.outcome in ("done", "existed"):
            data = {
                "stored_event_id": image.stored_event_id,
                "capture_id": image.capture_id,
                "label": image.label,
                "part": part,
                "key": key,
                "bucket": self.settings.s3.bucket,
                "bytes": len(body),
                "sha256": sha,
                "existed": result.outcome == "existed",
            }
            env = self.bus.envelope(EventType.UPLINK_UPLOADED, data)
            self.stores.record(image, part, key, len(body), sha, "done", env)  # durable first
            with self._count_lock:
                self.shipped["objects"] += 1
            self._announce("objects", image.stored_event_id, part, env)
            return
        code = {
            "conflict": ErrorCode.UPLINK_OBJECT_CONFLICT,
            "bad_digest": ErrorCode.UPLINK_BAD_DIGEST,
        }.get(result.outcome, ErrorCode.UPLINK_REFUSED)
        self.stores.record(image, part, key, len(body), sha, result.outcome, None)
        log.error("%s: %s %s", key, result.outcome, result.detail)
        self.bus.error(code, f"{key}: {result.detail}")

    def _report_unsent(self) -> bool:
        """Images retention deleted before the site had every object: one fgc.uplink.unsent.v1 each."""
        found = self.stores.deleted_unsent(limit=20)
        for image, reason, retention_id, parts in found:
            data: dict[str, Any] = {
                "stored_event_id": image.stored_event_id,
                "capture_id": image.capture_id,
                "label": image.label,
                "path": image.path,
                "parts": parts,
            }
            if reason:
                data["reason"] = reason
            if retention_id:
                data["retention_event_id"] = retention_id
            env = self.bus.envelope(EventType.UPLINK_UNSENT, data)
            self.stores.record_unsent(image.stored_event_id, env)
            log.warning("image %s left the rig unsent (%s): %s", image.path, reason, ", ".join(parts))
            self._announce("unsent", image.stored_event_id, "", env)
        return bool(found)

    # ---- announcing -------------------------------------------------------------------------------
    def _announce(self, table: str, stored_event_id: str, part: str, env: dict[str, Any]) -> None:
        k = kind(env["type"])
        try:
            info = self.bus.publish_envelope(k.topic_for(self.rig), env, qos=k.qos)
        except Exception as exc:  # recorded: announced again at the next start
            log.warning("could not publish %s: %s", env["type"], exc)
            return
        with self._state_lock:
            self._pending.append((info, table, stored_event_id, part))

    def check_announced(self) -> None:
        with self._state_lock:
            pending, self._pending = self._pending, []
        keep = []
        for item in pending:
            if acknowledged(item[0]):
                self.stores.announced(item[1], item[2], item[3])
            else:
                keep.append(item)
        with self._state_lock:
            self._pending = keep + self._pending

    def _announce_unannounced(self) -> None:
        for table, sid, part, env in list(self.stores.unannounced()):
            self._announce(table, sid, part, env)

    # ---- control ----------------------------------------------------------------------------------
    def _on_control(self, ev: Event) -> None:
        active, answers = uplink_request(ev.data)
        if active is None:
            return  # not the uplink's
        cid = ev.data.get("correlation_id") or ev.id
        reason = expired_reason(ev.envelope, CONTROL_MAX_AGE_MS, self.wall_ms())
        if reason is not None:
            message = f"control request {cid!r} {reason}"
            log.warning("refused: %s", message)
            self.bus.error(ErrorCode.INPUT_EXPIRED, message, topic=ev.topic, input=ev.payload)
            if answers:
                self._result(cid, ev.id, False, f"{ErrorCode.INPUT_EXPIRED}: {message}")
            return
        if active:
            self._resume()
        else:
            self._pause()
        if answers:
            self._result(cid, ev.id, True, None, {"uplink_active": active})
        self.publish_state(force=True)

    def _on_invalid_control(self, rejection: Rejection, msg: Any) -> None:
        doc = rejection.document
        data = doc.get("data") if isinstance(doc, dict) else None
        if isinstance(data, dict):
            _, answers = uplink_request(data)
            if answers:
                cid = data.get("correlation_id") or (doc or {}).get("id") or "?"
                self._result(str(cid)[:64], None, False, f"{rejection.code}: {rejection.reason}"[:512])

    def _result(self, cid: str, request_id: str | None, accepted: bool, reason: str | None, applied=None) -> None:
        data: dict[str, Any] = {"correlation_id": cid, "accepted": accepted}
        if request_id:
            data["request_id"] = request_id
        if reason:
            data["reason"] = reason[:512]
        if applied:
            data["applied"] = applied
        self.bus.publish(EventType.CONTROL_RESULT, data)

    def _pause(self) -> None:
        self.paused = True
        for f in list(self._inflight.values()):
            f.cancel()  # only what has not started: a running PUT ends by itself
        for link in self.links.values():
            if link.state not in (LinkState.PAUSED, LinkState.STOPPED):
                link.fire(LinkTrigger.PAUSE)

    def _resume(self) -> None:
        self.paused = False
        for link in self.links.values():
            if link.state == LinkState.PAUSED:
                link.fire(LinkTrigger.RESUME)
        self._wake.set()

    # ---- state ------------------------------------------------------------------------------------
    def lag(self) -> Lag:
        if not self.stores.has_store():
            return Lag()
        events, oldest_ev = self.stores.lag(LANE_EVENTS, self.cursors[LANE_EVENTS])
        telemetry, oldest_tm = self.stores.lag(LANE_TELEMETRY, self.cursors[LANE_TELEMETRY])
        images, nbytes, oldest_img = self.stores.image_lag()
        oldest = [t for t in (oldest_ev, oldest_tm, oldest_img) if t is not None]
        age = (self.wall_ms() - min(oldest)) / 1000.0 if oldest else None
        return Lag(events, telemetry, images, nbytes, age)

    def state(self) -> dict[str, Any]:
        reason = "; ".join(f"{n}: {ln.reason}" for n, ln in self.links.items() if ln.reason) or None
        return state_data(
            site=self.settings.site,
            paused=self.paused,
            links={n: ln.state.value for n, ln in self.links.items()},
            lag=self.lag(),
            cursors=self.cursors,
            shipped=self.shipped,
            bandwidth=self.settings.bandwidth_bytes_s,
            reason=reason,
            disk_free_bytes=self._disk_free(),
        )

    def _disk_free(self) -> int | None:
        try:
            return shutil.disk_usage(self.output_dir).free
        except OSError:
            return None

    def publish_state(self, force: bool = False) -> None:
        """The retained state event: on every change of a link, at most every status_s while there is a
        backlog, and once a minute when caught up (each state event is itself an event to ship: a caught-up
        uplink would otherwise announce its own last announcement forever)."""
        now = self.clock()
        with self._state_lock:
            if not force and now - self._last_state_at < self.settings.status_s:
                return
        data = self.state()
        with self._state_lock:
            last = self._last_state
            if not force and last is not None:
                if data == last:
                    return
                idle = _caught_up(data)
                changed = any(data.get(k) != last.get(k) for k in SIGNIFICANT)
                turned = changed or idle != _caught_up(last)
                if idle and not turned and now - self._last_state_at < max(IDLE_STATE_S, self.settings.status_s):
                    return
            self._last_state, self._last_state_at = data, now
        self.metrics.update(data)
        try:
            self.bus.publish(EventType.UPLINK_STATE, data)
        except Exception as exc:
            log.warning("could not publish the state event: %s", exc)


def _wait_all(futures: list[Future[None]]) -> LinkDown | None:
    """Until every upload of a step has ended; the first LinkDown (what had not started yet is cancelled:
    it waits for the next step), and any other failure raised (a bug, logged by the loop)."""
    failures: list[BaseException] = []
    for f in as_completed(futures):
        exc = None if f.cancelled() else f.exception()
        if exc is None:
            continue
        failures.append(exc)
        if isinstance(exc, LinkDown):
            for other in futures:
                other.cancel()
    for failure in failures:
        if not isinstance(failure, LinkDown):
            raise failure
    return next((e for e in failures if isinstance(e, LinkDown)), None)


def _done(fn: Callable[[], None]) -> Future[None]:
    """fn run here and now, as a finished future (one object needs no pool)."""
    f: Future[None] = Future()
    try:
        fn()
        f.set_result(None)
    except BaseException as exc:
        f.set_exception(exc)
    return f


def build(cfg: ServiceConfig[UplinkSettings], bus: BusBase | None = None) -> Uplink:
    s = cfg.service
    store_path, output_dir = s.db_path, s.output_dir
    if not store_path or not output_dir:  # default to the recorder's (the same TOML file)
        from recorder.config import RecorderSettings

        try:
            rec = load_config("recorder", RecorderSettings, cfg.path).service
        except ConfigError:
            rec = RecorderSettings()
        store_path = store_path or rec.db_path
        output_dir = output_dir or rec.output_dir
    return Uplink(cfg, bus=bus, store_path=store_path, output_dir=output_dir)
