"""The whole site as one object: CA, PostgreSQL, SeaweedFS, the central broker; start, stop, add a rig."""

from __future__ import annotations

import logging
from collections.abc import Iterable

from fgc_common.provision import MosquittoSettings, certs

from .central_broker import CentralBroker
from .config import SiteSettings
from .migrate import migrate
from .postgres import Postgres
from .procs import Proc
from .rigs import RigBundle, add_rig
from .seaweed import Seaweed

log = logging.getLogger("fgc.fgc_site.site")

PARTS = ("postgres", "seaweedfs", "mosquitto")  # the order they start in (the CA and migrations first)


def ensure_tls(site: SiteSettings) -> None:
    """The site's CA and its server certificate for tls_hosts (deploy/mosquitto/certs.sh; kept when present)."""
    # made here, 0755: certs.sh would make it 0700, and PostgreSQL runs as another user under it (as root)
    site.root.mkdir(parents=True, exist_ok=True)
    site.root.chmod(0o755)
    certs(MosquittoSettings(tls_dir=str(site.path("tls")), tls_hosts=site.tls_hosts))


class Site:
    def __init__(
        self,
        settings: SiteSettings,
        weed_ports: dict[str, int] | None = None,
        operators: dict[str, list[str]] | None = None,
    ):
        """operators: central broker user -> the rigs it may steer (the site dashboard's accounts)."""
        self.settings = settings
        self.pg = Postgres(settings)
        self.weed = Seaweed(settings, weed_ports)
        self.broker = CentralBroker(settings, operators=operators)
        self.extra: list[Proc] = []  # programs started with the site (the site dashboard)

    def start(self, parts: Iterable[str] = PARTS) -> Site:
        """Every server (or only `parts`, in PARTS' order: one compose container each runs one part)."""
        wanted = set(parts)
        ensure_tls(self.settings)
        try:
            if "postgres" in wanted:
                self.pg.start()
                self.pg.bootstrap()
                migrate(self.pg)
                self.pg.ensure_dashboard_role()
            if "seaweedfs" in wanted:
                self.weed.start()
            if "mosquitto" in wanted:
                self.broker.start()
        except BaseException:
            self.stop()
            raise
        log.info("site %s up in %s", self.settings.name, self.settings.root)
        return self

    def stop(self) -> None:
        for p in reversed(self.extra):
            p.stop()
        self.broker.stop()
        self.weed.stop()
        self.pg.stop()

    def processes(self) -> list[Proc]:
        procs = [self.pg.proc, self.broker.proc, *self.weed.procs.values(), *self.extra]
        return [p for p in procs if p is not None]

    def reload(self) -> None:
        """SIGHUP of `fgc_site up`: the broker it runs rereads the users and rules on the shared volume."""
        if self.broker.proc is not None and self.broker.proc.running:
            log.info("SIGHUP: the central broker rereads its users and rules")
            self.broker.reload()

    def add_rig(self, rig: str) -> RigBundle:
        return add_rig(self.settings, rig, self.pg, self.weed, self.broker)
