"""Pure: what the uplink ships next and how, with no I/O.

- events: a store row -> the staging row the site's COPY takes (data as JSON text PostgreSQL's jsonb
  accepts), the lane it belongs to, the priority between lanes;
- images: which object goes next (thumbnails newest first, then the backlog oldest first), what a
  store's answer to a conditional PUT means;
- the state event's data (lag, links, cursors) and the uplink's share of a control request.
"""

from __future__ import annotations

import base64
import json
import posixpath
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from fgc_common.site_registry import LANE_EVENTS, LANE_TELEMETRY, LANES, PARTS_BY_NAME, object_key

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

# ---- events ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StoreRow:
    """One row of the recorder's events table, as the uplink reads it."""

    pos: int
    id: str
    type: str
    source: str
    sequence: int
    time: str  # RFC 3339, as the envelope has it
    payload: bytes


def staging_row(rig: str, row: StoreRow) -> tuple[str, str, str, str, int, str, int, str]:
    """The COPY row (fgc_common.site_registry.STAGING_COLUMNS) of one stored event.

    `data` is the envelope's data as JSON text; jsonb cannot hold the NUL character, so a \\u0000 in a
    string (valid JSON, which the recorder keeps as received) becomes U+FFFD at the site, and an
    envelope the store kept but nobody can parse any more is shipped as {"fgc_unparsed": <base64>}:
    the event reaches the site either way, with its id."""
    try:
        env = json.loads(row.payload)
        data = env["data"] if isinstance(env, dict) and isinstance(env.get("data"), dict) else {"fgc_data": env}
        text = json.dumps(data, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    except (ValueError, TypeError, RecursionError):
        text = json.dumps({"fgc_unparsed": base64.b64encode(row.payload).decode()})
    if "\\u0000" in text:
        text = text.replace("\\u0000", "\\ufffd")
    return (rig, row.id, row.type, row.source, row.sequence, row.time, row.pos, text)


# COPY's text format (PostgreSQL docs, "COPY ... File Formats"): a tab between columns, a newline after
# each row, a backslash, tab, newline and carriage return escaped inside a value, None as \\N


def _copy_value(v: Any) -> str:
    if v is None:
        return "\\N"
    text = str(v)
    # str.replace is a C scan that returns the same string when there is nothing to replace: far quicker
    # than a translate table for text that almost never holds these characters
    return text.replace("\\", "\\\\").replace("\t", "\\t").replace("\n", "\\n").replace("\r", "\\r")


def copy_text(rows: Iterable[tuple[Any, ...]]) -> bytes:
    """Staging rows as one block of COPY text (UTF-8): what psycopg's write_row would send row by row,
    made in one pass so the shipping thread only writes bytes."""
    lines = ["\t".join(map(_copy_value, row)) for row in rows]
    lines.append("")
    return "\n".join(lines).encode()


def next_lane(pending: Mapping[str, bool]) -> str | None:
    """Every other event before the bulk lane (telemetry): a backlog of telemetry never holds back a
    CamEvent, an error or a state change."""
    for lane in (LANE_EVENTS, LANE_TELEMETRY):
        if pending.get(lane):
            return lane
    return None


def batch_bytes(rows: Sequence[StoreRow]) -> int:
    return sum(len(r.payload) for r in rows)


# ---- images ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Image:
    """A catalogued image (the recorder's files table joined with its CamEvent)."""

    stored_event_id: str
    path: str  # <label>/<name>.jxl relative to the output directory
    label: str
    capture_id: str
    unix_ms: int
    bytes: int
    sha256: str | None
    has_thumbnail: bool

    @property
    def stem(self) -> str:
        return posixpath.basename(self.path).removesuffix(".jxl")

    def rel(self, part: str) -> str:
        """The part's file, relative to the output directory."""
        return posixpath.join(posixpath.dirname(self.path), self.stem + PARTS_BY_NAME[part].suffix)

    def key(self, rig: str, part: str) -> str:
        return object_key(rig, self.label, self.stem, part)

    def parts(self) -> tuple[str, ...]:
        return ("thumb", "jxl", "sidecar") if self.has_thumbnail else ("jxl", "sidecar")


@dataclass(frozen=True)
class Upload:
    image: Image
    part: str


def next_uploads(
    newest_first: Iterable[Image], oldest_first: Iterable[Image], done: set[tuple[str, str]], limit: int
) -> list[Upload]:
    """Up to `limit` objects to upload next: every missing thumbnail (newest image first) before any
    image or sidecar (oldest first, the order retention deletes in). `done` holds (stored_event_id,
    part) of every object the store confirmed or that will not be retried."""
    out: list[Upload] = []
    for img in newest_first:
        if len(out) >= limit:
            return out
        if img.has_thumbnail and (img.stored_event_id, "thumb") not in done:
            out.append(Upload(img, "thumb"))
    for img in oldest_first:
        for part in ("jxl", "sidecar"):
            if len(out) >= limit:
                return out
            if (img.stored_event_id, part) not in done:
                out.append(Upload(img, part))
    return out


def checksum_b64(sha256_hex: str) -> str:
    """S3's ChecksumSHA256 header: the digest in base64, not hex."""
    return base64.b64encode(bytes.fromhex(sha256_hex)).decode()


def existing_matches(head: Mapping[str, Any], sha256_hex: str) -> bool:
    """Whether an object the store already holds (a HEAD answer) has this sha256: by its checksum, or by
    the metadata fgc writes with every object."""
    want = checksum_b64(sha256_hex)
    if head.get("ChecksumSHA256"):
        return bool(head["ChecksumSHA256"] == want)
    meta = head.get("Metadata") or {}
    return bool(meta.get("sha256") == sha256_hex)


# ---- control and state -----------------------------------------------------------------------------

UPLINK_FIELDS = ("uplink_active",)


def uplink_request(data: Mapping[str, Any]) -> tuple[bool | None, bool]:
    """(the uplink_active the request asks for or None, whether the uplink answers it): the uplink
    answers a request that carries nothing but its own fields; the scheduler answers the rest."""
    active = data.get("uplink_active")
    if not isinstance(active, bool):
        return None, False
    others = set(data) - {"correlation_id", *UPLINK_FIELDS}
    return active, not others


@dataclass(frozen=True)
class Lag:
    events: int = 0
    telemetry: int = 0
    images: int = 0
    bytes: int = 0
    oldest_unsent_s: float | None = None


def state_data(
    *,
    site: str,
    paused: bool,
    links: Mapping[str, str],
    lag: Lag,
    cursors: Mapping[str, int],
    shipped: Mapping[str, int],
    bandwidth: int,
    reason: str | None,
    disk_free_bytes: int | None = None,
) -> dict[str, Any]:
    data: dict[str, Any] = {
        "site": site,
        "paused": paused,
        "links": {"postgres": links["postgres"], "s3": links["s3"]},
        "lag": {
            "events": lag.events,
            "telemetry": lag.telemetry,
            "images": lag.images,
            "bytes": lag.bytes,
            "oldest_unsent_s": None if lag.oldest_unsent_s is None else round(max(0.0, lag.oldest_unsent_s), 3),
        },
        "cursors": {lane: int(cursors.get(lane, 0)) for lane in LANES},
        "shipped": {k: int(shipped.get(k, 0)) for k in ("events", "duplicates", "objects", "bytes")},
        "bandwidth_bytes_s": bandwidth,
    }
    if reason:
        data["reason"] = reason[:2000]
    if disk_free_bytes is not None:
        data["disk_free_bytes"] = int(disk_free_bytes)
    return data
