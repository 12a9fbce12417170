"""The [recorder] table of the rig TOML file."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from fgc_common.config import Section

from .retention_policy import RetentionSettings
from .store import REJECTED_PREFIX_BYTES, WAL_MAX_BYTES


class RecorderSettings(Section):
    db_path: str = Field("run/events.sqlite", description="the SQLite event database (the recorder is its only writer)")
    batch_max: int = Field(500, ge=1, le=100_000, description="most messages committed in one transaction")
    batch_ms: int = Field(
        200,
        ge=0,
        le=60_000,
        description="longest a message waits for its commit while more keep arriving; "
        "a batch is committed at once when no more messages are waiting",
    )
    synchronous: Literal["NORMAL", "FULL"] = Field(
        "FULL", description="SQLite synchronous pragma: FULL survives power loss, NORMAL only a process crash"
    )
    gap_grace_ms: int = Field(
        2000,
        ge=0,
        le=600_000,
        description="how long a missing sequence number may still arrive late "
        "(MQTT orders per topic only) before it is reported as a gap",
    )
    session_expiry_s: int = Field(
        7 * 24 * 3600, ge=60, description="how long the broker keeps queueing for the recorder while it is down"
    )
    queue_max: int = Field(100_000, ge=100, description="received but not yet committed messages held in memory")
    queue_max_bytes: int = Field(
        64 * 1024 * 1024, ge=1024 * 1024, description="and their bytes; at either bound the network thread waits"
    )
    busy_timeout_s: float = Field(
        30.0, gt=0, le=600, description="how long a commit waits for a lock another process holds on the database"
    )
    output_dir: str = Field(
        "data", description="the encoder-worker's output directory: sidecars reconciled, files verified and retained"
    )
    reconcile_s: float = Field(
        60.0, ge=0, le=86400, description="how often the output directory's sidecars are reconciled; 0 = only at start"
    )
    rejected_prefix_bytes: int = Field(
        REJECTED_PREFIX_BYTES,
        ge=0,
        le=65536,
        description="of a rejected message, the table keeps this many first bytes, its length and its sha256",
    )
    wal_max_bytes: int = Field(
        WAL_MAX_BYTES,
        ge=1024 * 1024,
        description="the write-ahead log is cut back to this after a checkpoint (SQLite journal_size_limit); "
        "one that outgrew it while readers held it is checkpointed and truncated at the next retention check",
    )
    retention: RetentionSettings = Field(
        default_factory=RetentionSettings,
        description="[recorder.retention]: images by age and free space (bounded), events by type",
    )
    max_sources: int = Field(
        1024, ge=16, le=1_000_000, description="sources the gap tracker follows; the least recently seen is forgotten"
    )
