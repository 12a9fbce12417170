"""The dashboard's shell: two broker connections (viewing as `dashboard`, controls as
`[dashboard] control_username`), the read model behind a lock, the read-only store, and uvicorn run
programmatically on a socket bound in start() (a taken port fails the start; port 0 picks a free one)."""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from typing import Any

from fgc_common.bus import Bus, BusOptions, Event, RawMessage
from fgc_common.clock import unix_ms
from fgc_common.config import BrokerSettings, ServiceConfig
from fgc_common.registry import EventType, rig_filter
from fgc_common.schemas import MAX_PAYLOAD_BYTES, InvalidMessage, check_channel

from .auth import LoginLimiter, Sessions, load_or_create_password
from .config import DashboardSettings, Paths, is_loopback, resolve_paths
from .controls import ControlClient
from .disk import disk_report
from .images import ImageCache
from .metrics import Metrics
from .readmodel import RigState
from .serving import HttpServer, allowed_hosts, resolve_tls
from .store import StoreReader, StoreUnavailable

log = logging.getLogger("fgc.dashboard.service")

SEED_EVENTS = 5000  # past triggers and stored images that fill the mosaic after a restart
RECENT_FILES = 1000  # (capture id, label) -> stored event, to find a new image before the store has it
T = EventType


def broker_as(broker: BrokerSettings, username: str) -> BrokerSettings:
    """The same broker settings as another broker user: its own password comes from the usual lookup
    by username (<credentials_dir>/<username>.password), never the viewer's explicit one."""
    if username == broker.username:
        return broker
    fields = type(broker).model_fields
    update: dict[str, Any] = {"username": username}
    for name in ("password", "password_file"):
        if name in fields:
            update[name] = fields[name].default
    return broker.model_copy(update=update)


class Dashboard:
    def __init__(
        self,
        cfg: ServiceConfig[DashboardSettings],
        paths: Paths,
        bus: Bus | None = None,
        control_bus: Bus | None = None,
    ):
        self.cfg = cfg
        self.settings = s = cfg.service
        self.paths = paths
        self.rig = cfg.rig.name
        self.viewer_user = cfg.broker.username or "dashboard"
        self.bus = bus or Bus(broker_as(cfg.broker, self.viewer_user), self.rig, "dashboard", config_digest=cfg.digest)
        self.control_bus = control_bus or Bus(
            broker_as(cfg.broker, s.control_username),
            self.rig,
            "dashboard",
            options=BusOptions(announce=False, client_id=f"fgc-{self.rig}-dashboard-control"),
        )
        self.controls = ControlClient(self.control_bus, s.control_timeout_s, prefix="dash")
        self.state = RigState(self.rig, history_s=s.history_s)  # grid and timeouts: from the scheduler's state
        self.lock = threading.Lock()
        self.store = StoreReader(paths.db_path)
        self.cache = ImageCache(
            s.image_cache_items, s.image_cache_mb * 1024 * 1024, s.decode_concurrency, s.max_image_pixels
        )
        self.metrics = Metrics()
        self.reads_open = s.open_reads_on_loopback and is_loopback(s.host)
        self.tls = resolve_tls(cfg)  # ConfigError (exit 2): beyond loopback without a TLS pair
        self.allowed_hosts = allowed_hosts(s.allowed_hosts, s.host, self.tls)
        self.streams = StreamSlots(s.max_streams)
        self.sessions: Sessions | None = None
        self.limiter = LoginLimiter(time.monotonic)
        self.recent_files: OrderedDict[tuple[str, str], dict[str, Any]] = OrderedDict()
        self.stopping = threading.Event()
        self.port: int | None = None
        self.http: HttpServer | None = None
        self._threads: list[threading.Thread] = []

    # ---- life -----------------------------------------------------------------------------------
    def start(self) -> None:
        from .app import create_app

        self.sessions = Sessions(
            load_or_create_password(self.settings.login_password_file), self.settings.session_max_age_s
        )
        self.http = HttpServer(self.settings.host, self.settings.port)
        self.port = self.http.port
        self._seed()
        # raw: the bus would answer every invalid message with an fgc.error, repeating what the
        # message's consumer already reports (the recorder holds back for the same reason)
        self.bus.subscribe_raw(rig_filter(self.rig), self._on_raw, qos=1)
        self.bus.start(wait_s=None)
        self.control_bus.start(wait_s=None)
        self._spawn("dashboard-disk", self._poll_disk)
        self.http.run(
            create_app(self), name="dashboard-http", max_connections=self.settings.max_connections, tls=self.tls
        )
        log.info(
            "dashboard on %s://%s:%d/ (reads %s; viewer %s, controls as %s; store %s; images %s)",
            "https" if self.tls else "http",
            self.settings.host,
            self.port,
            "open on loopback" if self.reads_open else "need a login",
            self.viewer_user,
            self.settings.control_username,
            self.paths.db_path,
            self.paths.output_dir,
        )

    def stop(self) -> None:
        self.stopping.set()
        if self.http is not None:
            self.http.stop()
        for t in self._threads:
            t.join(2)
        self.control_bus.stop()
        self.bus.stop()

    def _spawn(self, name: str, target) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        t.start()
        self._threads.append(t)

    def _seed(self) -> None:
        """Fill the mosaic, each camera's latest image and the gaps from what the recorder already holds."""
        try:
            # the scheduler's last state first: it carries the grid the captures are placed on
            past = self.store.recent([T.SCHEDULER_STATE], 1) + self.store.recent(
                [T.CAMERA_TRIGGER, T.IMAGE_STORED], SEED_EVENTS
            )
            errors = self.store.recent([T.ERROR], 20)
            gaps = self.store.gaps(20)
        except StoreUnavailable as exc:
            log.info("no history to show yet: %s", exc)
            return
        # checked again as on the bus: a store written by an older recorder may hold what is refused now
        past_envs = [e for e in map(self._checked, past) if e is not None]
        error_envs = [(e, ev.time_ms) for ev in errors if (e := self._checked(ev)) is not None]
        with self.lock:
            for env in past_envs:
                self.state.seed(env)
                if env["type"] == T.IMAGE_STORED:
                    self._remember_file(env["data"])
            for env, at_ms in error_envs:
                self.state.seed_error(env["data"], at_ms)
            for g in reversed(gaps):
                self.state.seed_gap(g)
        log.info("seeded from the store: %d capture events, %d errors, %d gaps", len(past), len(errors), len(gaps))

    def _checked(self, ev: Any) -> dict[str, Any] | None:
        """A stored event's envelope if it passes the checks every bus message passes, else None."""
        try:
            env = self.bus.schemas.parse(ev.payload, MAX_PAYLOAD_BYTES)
            check_channel(env, ev.topic, bool(ev.retained), self.rig)
        except InvalidMessage as exc:
            log.warning("not shown from the store: event %s on %s: %s", ev.id, ev.topic[:200], exc)
            return None
        return env

    def _poll_disk(self) -> None:
        while not self.stopping.is_set():
            report = disk_report(self.paths.output_dir, self.paths.spool_dir)
            with self.lock:
                self.state.set_disk(report)
            self.stopping.wait(self.settings.disk_poll_s)

    # ---- bus thread -----------------------------------------------------------------------------
    def _on_raw(self, msg: RawMessage) -> None:
        try:
            env = self.bus.schemas.parse(bytes(msg.payload), MAX_PAYLOAD_BYTES)
            # as every consumer: the right topic for its type, and no retained copy of a type never
            # retained (a retained fgc.error planted once would otherwise be shown to every visitor)
            check_channel(env, msg.topic, bool(msg.retain), self.rig)
        except InvalidMessage as exc:
            with self.lock:
                self.state.rejected(msg.topic, exc.code, str(exc), unix_ms())
            return
        self._on_event(Event(msg.topic, env, bool(msg.retain), bytes(msg.payload)))

    def _on_event(self, ev: Event) -> None:
        now = unix_ms()
        with self.lock:
            self.state.apply(ev.topic, ev.envelope, ev.retained, now)
            if ev.type == T.IMAGE_STORED:
                self._remember_file(ev.data)
        if not ev.retained:
            self.metrics.observe(ev.type, ev.data)

    def _remember_file(self, data: dict[str, Any]) -> None:
        key = (str(data.get("capture_id")), str(data.get("label")))
        self.recent_files[key] = data
        self.recent_files.move_to_end(key)
        while len(self.recent_files) > RECENT_FILES:
            self.recent_files.popitem(last=False)

    # ---- for the routes -------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        with self.lock:
            return self.state.snapshot(unix_ms())

    def coverage(self) -> dict[str, Any]:
        with self.lock:
            return self.state.coverage_view(unix_ms())

    def stored_file(self, capture_id: str, label: str) -> dict[str, Any] | None:
        """The stored event of one camera's image of a capture: from the bus if recent, else the store."""
        with self.lock:
            data = self.recent_files.get((capture_id, label))
        if data is not None:
            return data
        try:
            return self.store.stored_event(capture_id, label)
        except StoreUnavailable:
            return None

    def health(self) -> dict[str, Any]:
        store_ok, store_detail = self.store.readable()
        return {
            "bus": self.bus.connected.is_set(),
            "control_bus": self.control_bus.connected.is_set(),
            "store": store_ok,
            "store_detail": store_detail,
        }


class StreamSlots:
    """At most `limit` open event streams: each builds a snapshot under the lock the bus thread takes."""

    def __init__(self, limit: int):
        self.limit = limit
        self.open = 0
        self._lock = threading.Lock()

    def take(self) -> bool:
        with self._lock:
            if self.open >= self.limit:
                return False
            self.open += 1
            return True

    def give(self) -> None:
        with self._lock:
            self.open = max(0, self.open - 1)


def build(cfg: ServiceConfig[DashboardSettings], bus: Bus | None = None) -> Dashboard:
    return Dashboard(cfg, resolve_paths(cfg), bus=bus)
