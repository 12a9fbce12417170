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

from dashboard.config import ControlTimeout, HttpPort, ImageCacheItems, WebSettings
from fgc_common.site_registry import operator_user
from fgc_site.config import OperatorAccount, OperatorAccounts, read_site_toml, table_error

__all__ = ["OperatorAccount", "SiteDashboardSettings", "load_dashboard", "operator_user"]


class SiteDashboardSettings(WebSettings):
    port: HttpPort = 26050
    tls_cert: str = Field(
        "",
        description="server certificate (PEM, chain first) to serve HTTPS with; '' = beyond loopback the site's "
        "own, <dir>/tls/server.crt; on loopback '' = plain HTTP",
    )
    control_timeout_s: ControlTimeout = 8.0
    image_cache_items: ImageCacheItems = 64
    offline_after_s: float = Field(
        5.0, gt=0, le=3600, description="a rig nothing was heard from for this long is shown offline"
    )
    pool_max: int = Field(8, ge=1, le=100, description="PostgreSQL connections of the dashboard's pool")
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
