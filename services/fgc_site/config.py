"""config/site.toml: one typed model a table, extra keys forbidden, every field described."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

from pydantic import Field, ValidationError, model_validator

from fgc_common import registry
from fgc_common.config import ConfigError, Section

DEFAULT_SITE_CONFIG = Path("config/site.toml")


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
