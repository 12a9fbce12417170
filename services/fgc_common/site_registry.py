"""The site's contracts, one row each: its PostgreSQL tables and roles, the S3 layout, the bridged topics, limits.

A rig's uplink (services/uplink), the site tooling (services/fgc_site), the central broker's ACL, the
bridge block of a rig's Mosquitto and the tables of docs/fleet.md all read these rows, so a table
name, an object key or a bridged topic is written once (here). The SQL of the tables lives in the
migrations (services/fgc_site/migrations); tests/fleet/test_site_schema.py holds a migrated database
to the columns listed here, and `make generate` renders docs/fleet.md's tables from them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from . import registry

# ---- PostgreSQL ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SiteTable:
    name: str
    summary: str
    columns: tuple[tuple[str, str], ...]  # (column, PostgreSQL type) in table order
    key: tuple[str, ...]
    rig_may: tuple[str, ...]  # what a rig's role may do to its own rows (row-level security on `rig`)
    partitioned: str = ""  # how, if the table is partitioned


# fmt: off
SITE_TABLES: tuple[SiteTable, ...] = (
    SiteTable("rigs", "Every rig the site knows, and its PostgreSQL role (`fgc-site add-rig`).",
              (("rig", "text"), ("role", "name"), ("created_at", "timestamp with time zone")),
              ("rig",), ()),
    SiteTable("events", "Every event of every rig, once: the rig's store shipped in store order.",
              (("rig", "text"), ("event_id", "text"), ("type", "text"), ("source", "text"), ("sequence", "bigint"),
               ("time", "timestamp with time zone"), ("store_pos", "bigint"), ("data", "jsonb"),
               ("received_at", "timestamp with time zone")),
              ("rig", "event_id", "time"), ("insert",), "by month on `time` (RANGE), a default partition for the rest"),
    SiteTable("captures", "One row a capture (its trigger event): when, where the gimbal pointed.",
              (("rig", "text"), ("capture_id", "text"), ("trigger_event_id", "text"), ("time", "timestamp with time zone"),
               ("unix_ms", "bigint"), ("yaw_deg", "double precision"), ("pitch_deg", "double precision"),
               ("grid_index", "integer"), ("labels", "jsonb")),
              ("rig", "capture_id"), ("insert",)),
    SiteTable("images", "One row a stored image (its CamEvent), with the S3 keys of its three objects.",
              (("rig", "text"), ("stored_event_id", "text"), ("capture_id", "text"), ("label", "text"),
               ("unix_ms", "bigint"), ("bytes", "bigint"), ("sha256", "text"), ("width", "integer"), ("height", "integer"),
               ("yaw_deg", "double precision"), ("pitch_deg", "double precision"), ("key_jxl", "text"),
               ("key_thumb", "text"), ("key_sidecar", "text"), ("time", "timestamp with time zone")),
              ("rig", "stored_event_id"), ("insert",)),
    SiteTable("objects", "One row an object the S3 store confirmed (an fgc.uplink.uploaded.v1 event).",
              (("rig", "text"), ("key", "text"), ("stored_event_id", "text"), ("part", "text"), ("bytes", "bigint"),
               ("sha256", "text"), ("uploaded_event_id", "text"), ("time", "timestamp with time zone")),
              ("rig", "key"), ("insert",)),
    SiteTable("uplink_progress", "Each rig's cursor per lane: the last store position the site holds.",
              (("rig", "text"), ("lane", "text"), ("last_pos", "bigint"), ("events", "bigint"),
               ("updated_at", "timestamp with time zone")),
              ("rig", "lane"), ("select", "insert", "update")),
)
# fmt: on

SITE_TABLES_BY_NAME = {t.name: t for t in SITE_TABLES}

# the columns a rig's uplink COPYs into its session's staging table, in this order
STAGING_TABLE = "fgc_staging"
STAGING_COLUMNS: tuple[str, ...] = ("rig", "event_id", "type", "source", "sequence", "time", "store_pos", "data")
INGEST_FUNCTION = "fgc_ingest_staging"  # moves the staged batch into events + catalog, advances the lane


@dataclass(frozen=True)
class SiteRole:
    name: str
    login: bool
    summary: str


SITE_OWNER = "fgc_site"  # owns the schema (migrations run as it); the server's superuser is another role
RIG_GROUP = "fgc_rig"
READER = "fgc_reader"
DASHBOARD_ROLE = "fgc_dashboard"  # the site dashboard's login: a member of READER, nothing else
RIG_ROLE_PREFIX = "rig_"

SITE_ROLES: tuple[SiteRole, ...] = (
    SiteRole(SITE_OWNER, True, "owns every table and function; `fgc-site migrate` runs as it"),
    SiteRole(RIG_GROUP, False, "the group of every rig role: INSERT on the tables above, row-level security on `rig`"),
    SiteRole(
        f"{RIG_ROLE_PREFIX}<rig>", True, "one rig (`fgc-site add-rig <rig>`): its own rows only, its own progress"
    ),
    SiteRole(READER, False, "reads every table (the site dashboard, people); writes nothing"),
    SiteRole(DASHBOARD_ROLE, True, "the site dashboard's login (`fgc-site up` makes it): a member of fgc_reader only"),
)

RIG_NAME = re.compile(registry.RIG_NAME_PATTERN)  # as [rig] name (fgc_common.config.RigSettings)


def rig_role(rig: str) -> str:
    """The PostgreSQL role of one rig (lower case: PostgreSQL folds unquoted names)."""
    if not RIG_NAME.match(rig):
        raise ValueError(f"{rig!r} is not a rig name")
    return RIG_ROLE_PREFIX + rig.lower().replace("-", "_")


# ---- lanes of the event outbox ---------------------------------------------------------------------

LANE_EVENTS = "events"  # everything but the bulk types, first
LANE_TELEMETRY = "telemetry"  # the bulk types, behind every other event
LANES = (LANE_EVENTS, LANE_TELEMETRY)
BULK_TYPES: frozenset[str] = frozenset({str(registry.EventType.MOTOR_TELEMETRY)})


def lane_of(event_type: str) -> str:
    return LANE_TELEMETRY if event_type in BULK_TYPES else LANE_EVENTS


# ---- S3 --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ObjectPart:
    part: str
    suffix: str  # after <unix_ms> (the image's stem)
    content_type: str
    summary: str


OBJECT_PARTS: tuple[ObjectPart, ...] = (
    ObjectPart("thumb", ".thumb.jpg", "image/jpeg", "the thumbnail; uploaded first, newest first"),
    ObjectPart("jxl", ".jxl", "image/jxl", "the image; its ChecksumSHA256 is the CamEvent's sha256"),
    ObjectPart("sidecar", ".json", "application/json", "the CamEvent as written beside the image"),
)
PARTS_BY_NAME = {p.part: p for p in OBJECT_PARTS}
OBJECT_KEY = "{rig}/{label}/{stem}{suffix}"  # <rig>/<label>/<unix_ms>.jxl and beside it
MAX_OBJECT_BYTES = 5 * 1024**3  # S3's single-part PUT limit: images stay single part (a whole-file sha256)


def object_key(rig: str, label: str, stem: str, part: str) -> str:
    return OBJECT_KEY.format(rig=rig, label=label, stem=stem, suffix=PARTS_BY_NAME[part].suffix)


def s3_prefix(rig: str) -> str:
    return f"{rig}/"


# ---- the live path: topics a rig's broker bridges to the central one ------------------------------


@dataclass(frozen=True)
class BridgeTopic:
    topic: str  # template with {rig}; other parameters as +
    direction: str  # out (rig -> site) or in (site -> rig)
    qos: int
    summary: str


def bridge_topics() -> tuple[BridgeTopic, ...]:
    """Every registry channel out with its own QoS (telemetry 0, events 1), control requests in.

    One line a channel rather than one `fgc/<rig>/# out 1`: overlapping lines would lift telemetry to
    QoS 1, and a line without a QoS bridges at 0 (DESIGN.md, the site layer)."""
    out: list[BridgeTopic] = []
    for k in registry.EVENTS:
        values = dict.fromkeys(k.params, "+")
        topic = k.topic.format(rig="{rig}", **values)
        if k.type == registry.EventType.CONTROL_SET:
            out.append(BridgeTopic(topic, "in", 1, "site operators' control requests (they expire)"))
        else:
            out.append(BridgeTopic(topic, "out", k.qos, k.type))
    return tuple(out)


BRIDGE_USER_PREFIX = "bridge_"
SITE_OPERATOR = "site_operator"  # control requests to every rig, reads everything
SITE_VIEWER = "site_viewer"  # reads everything
OPERATOR_USER_PREFIX = "site_op_"  # + a site dashboard account: control requests to that account's rigs only


def operator_user(account: str) -> str:
    """The central broker user of one site dashboard operator account ([dashboard] operators)."""
    return OPERATOR_USER_PREFIX + account


def bridge_user(rig: str) -> str:
    if not RIG_NAME.match(rig):
        raise ValueError(f"{rig!r} is not a rig name")
    return BRIDGE_USER_PREFIX + rig


# ---- limits ---------------------------------------------------------------------------------------

BATCH_MAX_ROWS = 5000  # most events one shipping transaction carries
BATCH_MAX_BYTES = 4 * 1024 * 1024  # and their COPY bytes
PARTITIONS_AHEAD_MONTHS = 3  # monthly partitions made ahead of now (`fgc-site migrate`, `fgc-site up`)
PARTITIONS_FROM = "2024-01-01"  # the first monthly partition; older events go to the default one


def render_table_doc() -> str:
    rows = ["| table | key | a rig may | what | columns |", "|---|---|---|---|---|"]
    for t in SITE_TABLES:
        cols = ", ".join(f"`{c}` {ty}" for c, ty in t.columns)
        part = f" Partitioned {t.partitioned}." if t.partitioned else ""
        rows.append(f"| `{t.name}` | {', '.join(t.key)} | {', '.join(t.rig_may) or '—'} | {t.summary}{part} | {cols} |")
    rows += ["", "| role | login | what |", "|---|---|---|"]
    rows += [f"| `{r.name}` | {'yes' if r.login else 'no'} | {r.summary} |" for r in SITE_ROLES]
    return "\n".join(rows) + "\n"


def render_layout_doc() -> str:
    rows = ["| object | key | content type | what |", "|---|---|---|---|"]
    for p in OBJECT_PARTS:
        key = OBJECT_KEY.format(rig="<rig>", label="<label>", stem="<unix_ms>", suffix=p.suffix)
        rows.append(f"| {p.part} | `{key}` | {p.content_type} | {p.summary} |")
    rows += ["", "| bridged topic | direction | QoS | what |", "|---|---|---|---|"]
    for b in bridge_topics():
        rows.append(f"| `{b.topic.replace('{rig}', '<rig>')}` | {b.direction} | {b.qos} | {b.summary} |")
    rows += [
        "",
        "| limit | value |",
        "|---|---|",
        f"| events in one shipping transaction | {BATCH_MAX_ROWS} rows, {BATCH_MAX_BYTES} bytes |",
        f"| largest object (single-part PUT) | {MAX_OBJECT_BYTES} bytes |",
        f"| monthly partitions made ahead | {PARTITIONS_AHEAD_MONTHS} |",
        f"| bulk lane (shipped behind every other event) | {', '.join(sorted(BULK_TYPES))} |",
    ]
    return "\n".join(rows) + "\n"


# ---- the rig broker's bridge block ----------------------------------------------------------------


def render_bridge(rig: str, host: str, port: int, user: str, password: str, ca_file: str) -> str:
    """The Mosquitto bridge block connecting a rig's broker to the site's (fgc_common.provision writes it,
    0600, from [uplink.bridge]). Every registry channel out with its own QoS, control requests in; TLS
    with the site's CA; a stable client id (the bridge user, bound to it at the site); a durable
    session (clean start off) within the broker's bounded queues. The live view only: the uplink's
    outbox is what makes the site complete."""
    user = user or bridge_user(rig)
    lines = [
        "# generated by fgc_common.site_registry.render_bridge from [uplink.bridge]: do not edit",
        f"connection fgc-{rig}-to-site",
        f"address {host}:{port}",
        "bridge_protocol_version mqttv50",
        f"remote_clientid {user}",
        f"remote_username {user}",
        f"remote_password {password}",
        f"local_clientid fgc-{rig}-bridge",
        f"bridge_cafile {ca_file}",
        "bridge_insecure false",
        "cleansession false",  # control requests wait at the site for a rig that is away (and expire)
        "try_private true",
        "notifications false",  # $SYS state topics are no contract at the site (its ACL refuses them)
        "restart_timeout 2 60",
        "keepalive_interval 30",
        "start_type automatic",
    ]
    lines += [f"topic {t.topic.format(rig=rig)} {t.direction} {t.qos}" for t in bridge_topics()]
    return "\n".join(lines) + "\n"
