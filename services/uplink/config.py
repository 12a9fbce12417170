"""The [uplink] table of the rig TOML file (a rig without it runs no uplink: docs/fleet.md)."""

from __future__ import annotations

from pydantic import Field

from fgc_common import registry
from fgc_common.config import Section
from fgc_common.site_registry import BATCH_MAX_BYTES, BATCH_MAX_ROWS


class PostgresLink(Section):
    host: str = Field("localhost", description="the site's PostgreSQL (a name in the site's certificate)")
    port: int = Field(5432, ge=1, le=65535, description="its port")
    database: str = Field("fgc", description="the site's database")
    user: str = Field("", description='this rig\'s role; "" = rig_<rig>')
    password_file: str = Field("", description="the role's password (from `fgc-site add-rig`)")
    connect_timeout_s: int = Field(10, ge=1, le=300, description="a connect that takes longer counts as a failure")
    statement_timeout_s: int = Field(120, ge=1, le=3600, description="a batch's transaction that takes longer fails")


class S3Link(Section):
    endpoint: str = Field("", description="the site's S3 gateway, https://host:port")
    bucket: str = Field("fgc", description="the site's bucket")
    access_key_file: str = Field("", description="this rig's S3 access key")
    secret_key_file: str = Field("", description="and its secret key")
    timeout_s: float = Field(60.0, gt=0, le=3600, description="connect and read timeout of one request")


class BridgeLink(Section):
    """The live path: the rig's Mosquitto bridged to the central one (fgc_common.provision writes the block)."""

    host: str = Field("", description='the central broker (a name in the site\'s certificate); "" = no bridge')
    port: int = Field(8883, ge=1, le=65535, description="its TLS port")
    user: str = Field("", description='this rig\'s bridge user; "" = bridge_<rig>')
    password_file: str = Field("", description="its password (from `fgc-site add-rig`)")
    max_queued_messages: int = Field(10_000, ge=10, description="bounded queue while the link is down (then it drops)")
    max_queued_bytes: int = Field(16 * 1024 * 1024, ge=1024, description="and its bytes")


class UplinkSettings(Section):
    site: str = Field("site1", pattern=registry.RIG_NAME_PATTERN, description="the site's name (in the state event)")
    ca_file: str = Field("", description="the site's CA certificate: PostgreSQL, S3 and the bridge verify against it")
    db_path: str = Field("", description='the recorder\'s event store, opened read-only; "" = [recorder] db_path')
    output_dir: str = Field("", description='the images; "" = [recorder] output_dir')
    state_path: str = Field("run/uplink.sqlite", description="the uplink's own state (uploads confirmed, announced)")
    batch_max: int = Field(2000, ge=1, le=BATCH_MAX_ROWS, description="most events in one shipping transaction")
    batch_max_bytes: int = Field(BATCH_MAX_BYTES // 2, ge=1024, le=BATCH_MAX_BYTES, description="and their bytes")
    bandwidth_bytes_s: int = Field(0, ge=0, description="cap on what the uplink sends (events and images); 0 = none")
    burst_bytes: int = Field(256 * 1024, ge=1024, description="how far the cap may be exceeded for a moment")
    upload_concurrency: int = Field(
        4, ge=1, le=32, description="objects PUT at once: keeps a slow link busy between one answer and the next"
    )
    poll_s: float = Field(1.0, gt=0, le=600, description="how often a caught-up uplink looks at the store again")
    retry_initial_s: float = Field(1.0, gt=0, le=600, description="backoff after a link failure, doubling")
    retry_max_s: float = Field(30.0, gt=0, le=3600, description="up to this")
    status_s: float = Field(5.0, gt=0, le=3600, description="the state event at most this often while things move")
    metrics_host: str = Field("127.0.0.1", description="where /metrics listens")
    metrics_port: int = Field(0, ge=0, le=65535, description="Prometheus /metrics; 0 = none")
    start_paused: bool = Field(False, description="start paused (an operator resumes it with control/set)")
    postgres: PostgresLink = Field(default_factory=PostgresLink)
    s3: S3Link = Field(default_factory=S3Link)
    bridge: BridgeLink = Field(default_factory=BridgeLink)
