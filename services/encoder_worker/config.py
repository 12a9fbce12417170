"""The [encoder_worker] table: where frames come from and go, JPEG XL settings, retry and rescan timing."""

from __future__ import annotations

import socket

from pydantic import Field, model_validator

from fgc_common import registry
from fgc_common.config import Section

INSTANCE_PATTERN = registry.INSTANCE_PATTERN


def default_instance() -> str:
    """The hostname, made safe for a client id (a container's hostname is stable across restarts)."""
    name = "".join(c if c.isalnum() or c in "_-" else "-" for c in socket.gethostname())
    return (name or "local")[:48]


class EncoderWorkerSettings(Section):
    spool_dir: str = Field("run/spool", description="directory the camera-service writes frames to")
    output_dir: str = Field("data", description="JPEG XL files go to <output_dir>/<label>/<unix_ms>.jxl")
    instance: str = Field(
        "",
        description="worker instance: the broker user encoder_worker_<instance>; empty = the first one of "
        "the provisioned users no other replica holds (docs/security.md)",
    )
    lossless: bool = Field(True, description="lossless JPEG XL (Bayer frames are always stored lossless)")
    effort: int = Field(3, ge=1, le=10, description="libjxl effort 1 (fast) .. 10 (slow, small)")
    distance: float = Field(1.0, gt=0.0, le=25.0, description="butteraugli distance when lossless = false")
    threads: int = Field(2, ge=0, le=64, description="libjxl worker threads (0 = libjxl's own choice)")
    nice: int = Field(
        10,
        ge=0,
        le=19,
        description="CPU niceness of the worker and its libjxl threads: encoding yields the rig's cores to the "
        "control path (settle -> trigger, camera delivery) whenever both want one (docs/performance.md)",
    )
    thumbnail_px: int = Field(256, ge=0, le=4096, description="longest side of the JPEG thumbnail; 0 = none")
    thumbnail_quality: int = Field(80, ge=1, le=100, description="JPEG quality of the thumbnail")
    publish_timeout_s: float = Field(10.0, gt=0, le=300, description="wait this long for the stored event's PUBACK")
    retry_initial_s: float = Field(1.0, gt=0, le=600, description="first retry delay after a failed write/publish")
    retry_max_s: float = Field(60.0, gt=0, le=3600, description="retry delay cap (doubles per failure)")
    rescan_s: float = Field(5.0, gt=0, le=3600, description="how often the spool is scanned for orphaned frames")
    orphan_age_s: float = Field(
        3.0, ge=0, le=3600, description="a spool file this old with no event is taken by the rescan"
    )
    rejected_max_files: int = Field(100, ge=1, le=100_000, description="files kept in <spool_dir>/rejected/")
    rejected_max_bytes: int = Field(
        256 * 1024 * 1024, ge=1024 * 1024, description="bytes kept there (the spool is often a tmpfs: memory)"
    )
    session_expiry_s: int = Field(
        86400, ge=60, le=30 * 86400, description="broker keeps a stopped worker's queued frame events this long"
    )

    @model_validator(mode="after")
    def _check(self) -> EncoderWorkerSettings:
        import re

        if self.instance and not re.match(INSTANCE_PATTERN, self.instance):
            raise ValueError(f"instance {self.instance!r} must match {INSTANCE_PATTERN}")
        if self.retry_max_s < self.retry_initial_s:
            raise ValueError("retry_max_s must be >= retry_initial_s")
        return self

    @property
    def instance_id(self) -> str:
        return self.instance or default_instance()
