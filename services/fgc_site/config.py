"""config/site.toml: one typed model a table, extra keys forbidden, every field described.

The operator accounts of [dashboard] are modelled here, not in the site dashboard: the site's central
broker gives each account its own user (fgc_site.central_broker), so the site reads them too, while the
rest of [dashboard] is the site dashboard's alone (site_dashboard.config).
"""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, Field, ValidationError, field_validator, model_validator

from fgc_common import registry
from fgc_common.config import ConfigError, Section
from fgc_common.site_registry import RIG_NAME

DEFAULT_SITE_CONFIG = Path("config/site.toml")
ACCOUNT_NAME = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


class OperatorAccount(Section):
    name: str = Field(pattern=ACCOUNT_NAME.pattern, description="login name (also its broker user site_op_<name>)")
    rigs: list[str] = Field(default_factory=list, description="rigs this account may steer; ['*'] = every rig")

    @field_validator("rigs")
    @classmethod
    def _rig_names(cls, rigs: list[str]) -> list[str]:
        bad = [r for r in rigs if r != "*" and not RIG_NAME.match(r)]
        if bad:
            raise ValueError(f"not rig names: {bad}")
        return rigs

    def may_steer(self, rig: str) -> bool:
        return "*" in self.rigs or rig in self.rigs


def _unique(accounts: list[OperatorAccount]) -> list[OperatorAccount]:
    names = [a.name for a in accounts]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"operator names appear twice: {dup}")
    return accounts


# [dashboard] operators: SiteDashboardSettings' field and load_operators validate the same list
OperatorAccounts = Annotated[list[OperatorAccount], AfterValidator(_unique)]


class _Operators(Section):
    operators: OperatorAccounts


class PostgresSettings(Section):
    port: int = Field(26010, ge=1, le=65535, description="PostgreSQL's TCP port (TLS required)")
    database: str = Field("fgc", pattern=r"^[a-z_][a-z0-9_]{0,62}$", description="the site's database")
    bin_dir: str = Field("/usr/lib/postgresql/15/bin", description="initdb, postgres, pg_isready of PostgreSQL 15")
    shared_buffers_mb: int = Field(128, ge=16, le=65536, description="shared_buffers")
    max_connections: int = Field(200, ge=10, le=10000, description="one a rig's uplink, plus the site's readers")


class SeaweedSettings(Section):
    master_port: int = Field(26020, ge=1, le=65535, description="weed master (HTTP)")
    volume_ports: list[int] = Field([26021, 26022, 26023], min_length=2, description="one weed volume server each")
    filer_port: int = Field(26024, ge=1, le=65535, description="weed filer (HTTP)")
    s3_port: int = Field(26025, ge=1, le=65535, description="the S3 gateway, plain HTTP on the site host (site tools)")
    s3_https_port: int = Field(26026, ge=1, le=65535, description="the S3 gateway over TLS (rigs)")
    grpc_offset: int = Field(100, ge=1, le=20000, description="each server's gRPC port is its HTTP port + this")
    replication: str = Field("001", pattern=r"^[0-9]{3}$", description="SeaweedFS replica placement (xyz)")
    volume_size_limit_mb: int = Field(256, ge=8, le=30000, description="a volume is sealed at this size")
    bucket: str = Field("fgc", pattern=r"^[a-z0-9][a-z0-9.-]{1,61}[a-z0-9]$", description="the one bucket")

    @model_validator(mode="after")
    def _replicas_fit(self) -> SeaweedSettings:
        copies = 1 + sum(int(c) for c in self.replication)
        if copies > len(self.volume_ports):
            raise ValueError(f"replication {self.replication} keeps {copies} copies: needs that many volume_ports")
        return self


class CentralBrokerSettings(Section):
    port: int = Field(26040, ge=1, le=65535, description="password listener on the site host only")
    tls_port: int = Field(26041, ge=1, le=65535, description="TLS listener for the rigs' bridges and operators")


class SiteSettings(Section):
    name: str = Field("site1", pattern=registry.RIG_NAME_PATTERN, description="the site's name")
    dir: str = Field("run/site", description="every server's data, the site's CA and secrets, the rigs' bundles")
    host: str = Field("127.0.0.1", description="the address every server binds to")
    tls_hosts: list[str] = Field(["localhost", "127.0.0.1"], description="names in the site's server certificate")
    postgres: PostgresSettings = Field(default_factory=PostgresSettings)
    seaweedfs: SeaweedSettings = Field(default_factory=SeaweedSettings)
    mosquitto: CentralBrokerSettings = Field(default_factory=CentralBrokerSettings)

    @property
    def root(self) -> Path:
        return Path(self.dir).absolute()

    def path(self, *parts: str) -> Path:
        return self.root.joinpath(*parts)


def site_config_path(explicit: str | os.PathLike[str] | None = None) -> Path:
    if explicit:
        return Path(explicit)
    return Path(os.environ.get("FGC_SITE_CONFIG", DEFAULT_SITE_CONFIG))


def read_site_toml(file: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(file.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{file}: cannot read the site config: {exc}") from None


def table_error(file: Path, table: str, exc: ValidationError) -> ConfigError:
    """The message of a bad [table]: each key with what is wrong with it."""
    lines = [f"{file}: invalid [{table}] table"]
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"])
        lines.append(f"  [{table}] {where}: {err['msg']}")
    return ConfigError("\n".join(lines))


def load_operators(path: str | os.PathLike[str]) -> list[OperatorAccount]:
    """[dashboard] operators of the site TOML (none when absent); a bad account names its key."""
    file = Path(path)
    table = read_site_toml(file).get("dashboard", {})
    try:
        return _Operators.model_validate({"operators": table.get("operators", [])}).operators
    except ValidationError as exc:
        raise table_error(file, "dashboard", exc) from None


def load_site(path: str | os.PathLike[str] | None = None) -> SiteSettings:
    """[site] of the site TOML, validated; a bad key or value names the table and key."""
    file = site_config_path(path)
    if not file.is_file():
        raise ConfigError(f"{file}: site config not found (set --config or FGC_SITE_CONFIG)")
    try:
        raw = tomllib.loads(file.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{file}: not valid TOML: {exc}") from None
    unknown = sorted(set(raw) - {"site", "dashboard"})  # [dashboard]: site_dashboard.config validates it
    if unknown:
        raise ConfigError(f"{file}: unknown table(s) {unknown}; only [site] (and its sub-tables) and [dashboard]")
    try:
        return SiteSettings.model_validate(raw.get("site", {}))
    except ValidationError as exc:
        lines = [f"{file}: invalid site configuration"]
        for err in exc.errors():
            *table, key = ["site", *(str(p) for p in err["loc"])]
            lines.append(f"  [{'.'.join(table)}] {key}: {err['msg']}")
        raise ConfigError("\n".join(lines)) from None
