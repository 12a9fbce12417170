"""The [dashboard] table of the site TOML: one typed model, extra keys forbidden, every field described.

Operator accounts are listed here: each names the rigs it may steer (a viewer of every other rig). The same
list gives each account its own user on the central broker, whose ACL lets it write only those rigs'
control topics (fgc_site.central_broker), so the dashboard's check is not the only one: their model is
the site's (fgc_site.config.OperatorAccount), which reads them too.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field, ValidationError

from fgc_common.config import Section
from fgc_common.site_registry import operator_user
from fgc_site.config import OperatorAccount, OperatorAccounts, read_site_toml, table_error

__all__ = ["OperatorAccount", "SiteDashboardSettings", "load_dashboard", "operator_user"]


class SiteDashboardSettings(Section):
    host: str = Field(
        "127.0.0.1", description="address to listen on; anything but loopback needs TLS and a login for every page"
    )
    port: int = Field(26050, ge=0, le=65535, description="HTTP(S) port (0 = any free port, logged at start)")
    tls_cert: str = Field(
        "",
        description="server certificate (PEM) to serve HTTPS with; '' = beyond loopback the site's own, "
        "<dir>/tls/server.crt",
    )
    tls_key: str = Field("", description="its private key; '' = beside tls_cert, server.key")
    allowed_hosts: list[str] = Field(
        default_factory=list,
        description="Host header values served (DNS rebinding guard); [] = loopback names, the bind address, "
        "the certificate's names",
    )
    max_connections: int = Field(
        64, ge=4, le=10_000, description="concurrent connections and requests (uvicorn limit_concurrency)"
    )
    open_reads_on_loopback: bool = Field(True, description="read-only pages need no login while listening on loopback")
    session_max_age_s: int = Field(12 * 3600, ge=60, le=30 * 86400, description="how long a login lasts")
    offline_after_s: float = Field(
        5.0, gt=0, le=3600, description="a rig nothing was heard from for this long is shown offline"
    )
    control_timeout_s: float = Field(
        8.0, gt=0, le=60, description="wait this long for a rig's control/result before saying it did not answer"
    )
    stream_period_s: float = Field(1.0, gt=0, le=60, description="how often the fleet page's event stream sends")
    pool_max: int = Field(8, ge=1, le=100, description="PostgreSQL connections of the dashboard's pool")
    image_cache_items: int = Field(64, ge=1, le=10_000, description="decoded images kept in memory (LRU)")
    image_cache_mb: int = Field(256, ge=1, le=65536, description="memory bound of that cache")
    operators: OperatorAccounts = Field(
        default_factory=list, description="operator accounts; the password of each is generated on first start"
    )

    def account(self, name: str) -> OperatorAccount | None:
        return next((a for a in self.operators if a.name == name), None)


def load_dashboard(path: str | os.PathLike[str]) -> SiteDashboardSettings:
    """[dashboard] of the site TOML (defaults when absent); a bad key or value names the table and key."""
    file = Path(path)
    raw = read_site_toml(file)
    try:
        return SiteDashboardSettings.model_validate(raw.get("dashboard", {}))
    except ValidationError as exc:
        raise table_error(file, "dashboard", exc) from None
