"""The [dashboard] table, and the paths it borrows from the recorder's and encoder-worker's tables.

The scan grid and the scheduler's timeouts are not read from [scheduler]: the scheduler publishes them in
its retained state (each unit may have its own overrides, so the two could silently differ)."""

from __future__ import annotations

import ipaddress
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field

from fgc_common import registry
from fgc_common.config import ConfigError, Section, ServiceConfig, load_config

log = logging.getLogger("fgc.dashboard.config")


# Shared by both dashboards' tables with a default each: the bounds and the words are written once here
HttpPort = Annotated[int, Field(ge=0, le=65535, description="HTTP(S) port (0 = any free port, logged at start)")]
ControlTimeout = Annotated[
    float, Field(gt=0, le=60, description="wait this long for a rig's control/result before saying it did not answer")
]
ImageCacheItems = Annotated[int, Field(ge=1, le=10_000, description="decoded full images kept in memory (LRU)")]


class WebSettings(Section):
    """What the rig's and the site's dashboard tables share: where they listen, the TLS pair, the login, the
    limits (dashboard.serving serves both by them). Each table gives its own port, control timeout and
    image cache size, and says where its default TLS pair is."""

    host: str = Field(
        "127.0.0.1",
        description="address to listen on; anything but loopback needs TLS and a login for every page",
    )
    port: HttpPort
    tls_cert: str = Field("", description="server certificate (PEM, chain first) to serve HTTPS with")
    tls_key: str = Field("", description="its private key; '' = beside tls_cert, server.key")
    allowed_hosts: list[str] = Field(
        default_factory=list,
        description="Host header values served (DNS rebinding guard; '*.example.org' allowed); "
        "[] = loopback names, the bind address, the certificate's names and, bound to every address, "
        "this machine's names",
    )
    open_reads_on_loopback: bool = Field(
        True, description="read-only pages need no login while the dashboard listens on loopback only"
    )
    session_max_age_s: int = Field(12 * 3600, ge=60, le=30 * 86400, description="how long a login lasts")
    control_timeout_s: ControlTimeout
    stream_period_s: float = Field(1.0, gt=0, le=60, description="how often a page's event stream sends")
    image_cache_items: ImageCacheItems
    image_cache_mb: int = Field(256, ge=1, le=65536, description="memory bound of that cache")
    max_connections: int = Field(
        64, ge=4, le=10_000, description="concurrent HTTP connections and requests at most (uvicorn limit_concurrency)"
    )


class DashboardSettings(WebSettings):
    port: HttpPort = 8080
    tls_cert: str = Field(
        "",
        description="server certificate (PEM, chain first) to serve HTTPS with; '' = beyond loopback the one "
        "`make certs` made, <[mosquitto] tls_dir>/server.crt; on loopback '' = plain HTTP",
    )
    control_timeout_s: ControlTimeout = 5.0
    image_cache_items: ImageCacheItems = 32
    control_username: str = Field(
        "dashboard_control",
        pattern=registry.BROKER_USER_PATTERN,
        description="broker user of the second connection, the one that publishes control/set",
    )
    login_password_file: str = Field(
        "run/credentials/dashboard_login.password",
        description="operator login password (or token); generated with mode 0600 on first start if missing",
    )
    db_path: str = Field("", description="the recorder's event database, opened read-only; '' = [recorder] db_path")
    output_dir: str = Field("", description="where the images are; '' = [encoder_worker] output_dir")
    spool_dir: str = Field("", description="the frame spool whose use is shown; '' = [encoder_worker] spool_dir")
    history_s: int = Field(600, ge=60, le=86400, description="time span of the yaw/pitch and capture-rate plot")
    disk_poll_s: float = Field(5.0, gt=0, le=3600, description="how often disk free space and spool use are measured")
    max_streams: int = Field(16, ge=1, le=1000, description="open event streams at most; one more is refused (503)")
    decode_concurrency: int = Field(2, ge=1, le=64, description="full images decoded from JPEG XL at the same time")
    max_image_pixels: int = Field(
        64_000_000, ge=1, le=1_000_000_000, description="a larger image (width x height) is never decoded"
    )


@dataclass(frozen=True)
class Grid:
    """The scan grid as the mosaic draws it: distinct yaw columns and pitch rows, and each index's waypoint."""

    points: tuple[tuple[float, float], ...] = ()  # grid index -> (yaw, pitch), in the scheduler's order

    @classmethod
    def from_state(cls, points: Any) -> Grid | None:
        """The grid a fgc.scheduler.state carries (schema-checked: [[yaw, pitch], ...]), None if it has none."""
        if not isinstance(points, list):
            return None
        return cls(tuple((float(p[0]), float(p[1])) for p in points))

    @property
    def yaws(self) -> list[float]:
        return sorted({y for y, _ in self.points})

    @property
    def pitches(self) -> list[float]:
        return sorted({p for _, p in self.points}, reverse=True)  # highest row on top


@dataclass(frozen=True)
class Paths:
    db_path: Path
    output_dir: Path
    spool_dir: Path


def _other_table(cfg: ServiceConfig[Any], table: str, model: type) -> Any:
    """Another service's validated table from the same file (env overrides apply); its defaults if absent."""
    try:
        return load_config(table, model, cfg.path).service
    except ConfigError as exc:
        if f"missing table [{table}]" in str(exc):
            return model()
        raise


def resolve_paths(cfg: ServiceConfig[DashboardSettings]) -> Paths:
    from encoder_worker.config import EncoderWorkerSettings
    from recorder.config import RecorderSettings

    s = cfg.service
    db = s.db_path or _other_table(cfg, "recorder", RecorderSettings).db_path
    enc = None if (s.output_dir and s.spool_dir) else _other_table(cfg, "encoder_worker", EncoderWorkerSettings)
    out = s.output_dir or (enc.output_dir if enc is not None else "")
    spool = s.spool_dir or (enc.spool_dir if enc is not None else "")
    return Paths(Path(db), Path(out).absolute(), Path(spool).absolute())


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
