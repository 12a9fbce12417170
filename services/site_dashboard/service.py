"""The site dashboard's shell: the viewer connection to the central broker (TLS, the site CA, user
site_viewer) feeding the fleet read model, one connection a operator account (its own broker user)
for control requests, the PostgreSQL pool, the S3 client, and uvicorn on a socket bound in start()."""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Any

from pydantic import SecretStr

from dashboard.auth import LoginLimiter, Sessions, load_or_create_password
from dashboard.config import is_loopback
from dashboard.images import ImageCache
from dashboard.serving import HttpServer, allowed_hosts, site_tls
from fgc_common.bus import Bus, BusOptions, RawMessage
from fgc_common.clock import unix_ms
from fgc_common.config import BrokerSettings
from fgc_common.registry import EventType
from fgc_common.schemas import MAX_PAYLOAD_BYTES, InvalidMessage
from fgc_common.schemas import store as schema_store
from fgc_common.site_registry import DASHBOARD_ROLE, SITE_VIEWER
from fgc_site.central_broker import CentralBroker
from fgc_site.config import SiteSettings
from fgc_site.postgres import Postgres
from fgc_site.seaweed import s3_client
from fgc_site.secrets import secret

from .config import SiteDashboardSettings, operator_user
from .controls import Controls
from .fleet import Fleet, RigStats, rig_of
from .metrics import Metrics
from .objects import Objects
from .store import SiteStore, StoreUnavailable

log = logging.getLogger("fgc.site_dashboard.service")
STATS_S = 2.0  # the fleet's PostgreSQL figures are refreshed at most this often for the live stream
TICK_S = 0.5


def central_broker_settings(site: SiteSettings, port: int, user: str, password: str) -> BrokerSettings:
    host = site.tls_hosts[0] if site.tls_hosts else site.host
    return BrokerSettings(
        host=host,
        port=port,
        username=user,
        password=SecretStr(password),
        tls_ca=str(site.path("tls", "ca.crt")),
        keepalive_s=10,
    )


class SiteDashboard:
    def __init__(
        self,
        site: SiteSettings,
        settings: SiteDashboardSettings,
        *,
        broker_tls_port: int | None = None,
        pg_port: int | None = None,
        s3_endpoint: str | None = None,
    ):
        self.site = site
        self.settings = s = settings
        # beyond loopback HTTPS only (the site's own server certificate unless one is configured): ConfigError
        self.tls = site_tls(s.host, s.tls_cert, s.tls_key, Path(site.path("tls")), "site config [dashboard]")
        self.allowed_hosts = allowed_hosts(s.allowed_hosts, s.host, self.tls)
        broker = CentralBroker(site, tls_port=broker_tls_port)
        users = broker.users()
        self.schemas = schema_store()
        self.bus = Bus(
            central_broker_settings(site, broker.tls_port, SITE_VIEWER, users.get(SITE_VIEWER, "")),
            "site",
            "site_dashboard",
            options=BusOptions(announce=False, client_id="fgc-site-dashboard"),
            schemas=self.schemas,
        )
        op_buses = {}
        for acc in s.operators:
            user = operator_user(acc.name)
            op_buses[acc.name] = Bus(
                central_broker_settings(site, broker.tls_port, user, users.get(user, "")),
                "site",
                "site_dashboard",
                options=BusOptions(announce=False, client_id=f"fgc-site-dashboard-{acc.name}"),
                schemas=self.schemas,
            )
        self.controls = Controls(op_buses, s.control_timeout_s)
        pg = Postgres(site, port=pg_port)
        self.store = SiteStore(pg.dsn(DASHBOARD_ROLE, secret(site, f"postgres-{DASHBOARD_ROLE}")), s.pool_max)
        weed_endpoint = s3_endpoint or f"http://{site.host}:{site.seaweedfs.s3_port}"
        key, sec = "fgcadmin", secret(site, "s3-admin")  # Seaweed.admin_keys(): the gateway's static identity
        self.objects = Objects(
            s3_client(weed_endpoint, key, sec, retries={"max_attempts": 2}),
            site.seaweedfs.bucket,
            ImageCache(s.image_cache_items, s.image_cache_mb * 1024 * 1024),
        )
        self.fleet = Fleet(s.offline_after_s)
        self.lock = threading.Lock()
        self.metrics = Metrics()
        self.reads_open = s.open_reads_on_loopback and is_loopback(s.host)
        self.passwords: dict[str, str] = {}
        self.sessions: Sessions | None = None
        self.limiter = LoginLimiter(time.monotonic)
        self.stopping = threading.Event()
        self.changed = threading.Condition()
        self.version = 0  # bumped when a rig goes online/offline or anything arrives: the stream wakes
        self._stats: dict[str, RigStats] = {}
        self._stats_at = 0.0
        self._rigs: list[str] = []
        self.store_ok = False
        self.port: int | None = None
        self.http: HttpServer | None = None
        self._threads: list[threading.Thread] = []

    @property
    def password_dir(self) -> Path:
        return self.site.path("dashboard")

    # ---- life -----------------------------------------------------------------------------------
    def start(self) -> None:
        from .app import create_app

        for acc in self.settings.operators:
            self.passwords[acc.name] = load_or_create_password(self.password_dir / f"{acc.name}.password")
        self.sessions = Sessions(secret(self.site, "dashboard-session"), self.settings.session_max_age_s)
        self.http = HttpServer(self.settings.host, self.settings.port)
        self.port = self.http.port
        self.store.start()
        self.bus.subscribe_raw("fgc/#", self._on_raw, qos=1)
        self.bus.start(wait_s=None)
        self.controls.start()
        self._spawn("site-dashboard-tick", self._tick)
        self.http.run(
            create_app(self), name="site-dashboard-http", max_connections=self.settings.max_connections, tls=self.tls
        )
        log.info(
            "site dashboard on %s://%s:%d/ (reads %s; %d operator accounts, passwords in %s)",
            "https" if self.tls else "http",
            self.settings.host,
            self.port,
            "open on loopback" if self.reads_open else "need a login",
            len(self.settings.operators),
            self.password_dir,
        )

    def stop(self) -> None:
        self.stopping.set()
        with self.changed:
            self.changed.notify_all()
        if self.http is not None:
            self.http.stop()
        for t in self._threads:
            t.join(2)
        self.controls.stop()
        self.bus.stop()
        self.store.stop()

    def _spawn(self, name: str, target) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        t.start()
        self._threads.append(t)

    def _bump(self) -> None:
        with self.changed:
            self.version += 1
            self.changed.notify_all()

    def _tick(self) -> None:
        """Online/offline turns a rig by silence, which no message announces: checked twice a second."""
        while not self.stopping.wait(TICK_S):
            with self.lock:
                turned = self.fleet.tick(unix_ms())
            for rig, on in turned:
                log.info("rig %s %s", rig, "online" if on else "offline (nothing heard)")
            if turned:
                self._bump()

    # ---- bus thread -----------------------------------------------------------------------------
    def _on_raw(self, msg: RawMessage) -> None:
        rig = rig_of(msg.topic)
        if rig is None:
            return
        try:
            env = self.schemas.parse(bytes(msg.payload), MAX_PAYLOAD_BYTES)
        except InvalidMessage as exc:
            with self.lock:
                self.fleet.known(rig).state.rejected(msg.topic, exc.code, str(exc), unix_ms())
            return
        with self.lock:
            self.fleet.apply(msg.topic, env, bool(msg.retain), unix_ms())
        if env.get("type") == EventType.CONTROL_RESULT and not msg.retain and isinstance(env.get("data"), dict):
            self.controls.on_result(rig, env["data"])

    # ---- for the routes -------------------------------------------------------------------------
    def stats(self, fresh: bool = False) -> dict[str, RigStats]:
        """Every rig's figures from PostgreSQL (cached STATS_S for the stream; fresh for a page)."""
        now = time.monotonic()
        if fresh or now - self._stats_at > STATS_S:
            try:
                self._stats = self.store.fleet()
                self._rigs = sorted(self._stats)
                self.store_ok = True
            except StoreUnavailable as exc:
                self.store_ok = False
                log.warning("fleet figures unavailable: %s", exc)
            self._stats_at = now
        return self._stats

    def rows(self, fresh: bool = False) -> list[dict[str, Any]]:
        stats = self.stats(fresh)
        with self.lock:
            return self.fleet.rows(unix_ms(), stats, self._rigs)

    def rig_snapshot(self, rig: str) -> dict[str, Any]:
        now = unix_ms()
        with self.lock:
            live = self.fleet.known(rig) if rig in self.fleet.rigs else None
            snap = live.state.snapshot(now) if live is not None else None
        return {"rig": rig, "overview": snap}

    def known_rig(self, rig: str) -> bool:
        with self.lock:
            if rig in self.fleet.rigs:
                return True
        return rig in self.stats()

    def health(self) -> dict[str, Any]:
        store_ok, store_detail = self.store.readable()
        s3_ok, s3_detail = self.objects.readable()
        return {
            "bus": self.bus.connected.is_set(),
            "store": store_ok,
            "store_detail": store_detail,
            "s3": s3_ok,
            "s3_detail": s3_detail,
            "operators": {n: b.connected.is_set() for n, b in self.controls.buses.items()},
        }
