"""The site's PostgreSQL schema: migrations from empty and from the previous version, the tables as the
site registry lists them, and row-level security that keeps each rig to its own rows."""

from __future__ import annotations

import json

import psycopg
import pytest
from psycopg import sql

from fgc_common.site_registry import SITE_TABLES, STAGING_COLUMNS
from fgc_site.config import SiteSettings
from fgc_site.migrate import applied, migrate, migration_ids
from fgc_site.postgres import Postgres
from uplink.config import PostgresLink
from uplink.core import StoreRow
from uplink.pg_link import PgLink

pytestmark = pytest.mark.integration


def fresh_database(site, name: str) -> Postgres:
    """Another database on the site's server (the migration tests start from nothing)."""
    settings = SiteSettings.model_validate(
        {**site.settings.model_dump(), "postgres": {**site.settings.postgres.model_dump(), "database": name}}
    )
    pg = Postgres(settings, port=site.pg.port)
    with psycopg.connect(site.pg.admin_dsn(), autocommit=True) as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {}").format(sql.Identifier(name)))
    pg.bootstrap()
    return pg


def columns(pg: Postgres) -> dict[str, list[tuple[str, str]]]:
    with psycopg.connect(pg.owner_dsn()) as conn:
        rows = conn.execute(
            "SELECT table_name, column_name, data_type FROM information_schema.columns "
            "WHERE table_schema = 'public' AND table_name = ANY(%s) ORDER BY table_name, ordinal_position",
            ([t.name for t in SITE_TABLES],),
        ).fetchall()
    out: dict[str, list[tuple[str, str]]] = {}
    for table, col, ty in rows:
        out.setdefault(table, []).append((col, ty))
    return out


def test_migrations_from_empty_give_exactly_the_registry_tables(site):
    pg = fresh_database(site, "fgc_from_empty")
    assert migrate(pg) == migration_ids()
    assert migrate(pg) == []  # applied once
    got = columns(pg)
    for t in SITE_TABLES:
        assert got.get(t.name) == list(t.columns), t.name
    with psycopg.connect(pg.owner_dsn()) as conn:
        parts = conn.execute("SELECT count(*) FROM pg_inherits WHERE inhparent = 'events'::regclass").fetchone()[0]
        keys = conn.execute(
            "SELECT a.attname FROM pg_index i JOIN pg_attribute a ON a.attrelid = i.indrelid "
            "AND a.attnum = ANY(i.indkey) WHERE i.indrelid = 'events'::regclass AND i.indisprimary"
        ).fetchall()
    assert parts > 36  # monthly from 2024-01, a few ahead, and the default partition
    assert {k for (k,) in keys} == {"rig", "event_id", "time"}


def test_migrating_from_the_previous_version_keeps_the_events_and_fills_the_catalog(site):
    pg = fresh_database(site, "fgc_from_v1")
    first = migration_ids()[0]
    migrate(pg, upto=first)
    assert applied(pg) == [first]
    stored = {"capture_id": "c1", "label": "cam0", "path": "/data/cam0/1765593940123.jxl", "unix_ms": 1765593940123,
              "yaw_deg": 1.0, "pitch_deg": 2.0, "width": 4, "height": 4, "bytes": 10, "encode_ms": 1.0,
              "sha256": "ab" * 32, "thumbnail_path": "/data/cam0/1765593940123.thumb.jpg"}  # fmt: skip
    with psycopg.connect(pg.owner_dsn()) as conn:
        conn.execute("INSERT INTO rigs (rig, role) VALUES ('old', 'rig_old')")
        conn.execute(
            "INSERT INTO events (rig, event_id, type, source, sequence, time, store_pos, data) VALUES "
            "('old', 'e1', 'fgc.image.stored.v1', 'fgc/old/encoder_worker', 1, '2026-12-13T02:45:40.123Z', 1, %s)",
            (json.dumps(stored),),
        )
    migrate(pg)
    assert applied(pg) == migration_ids()
    with psycopg.connect(pg.owner_dsn()) as conn:
        assert conn.execute("SELECT count(*) FROM events").fetchone()[0] == 1
        img = conn.execute("SELECT stored_event_id, key_jxl, key_thumb, key_sidecar, sha256 FROM images").fetchall()
    assert img == [("e1", "old/cam0/1765593940123.jxl", "old/cam0/1765593940123.thumb.jpg",
                    "old/cam0/1765593940123.json", "ab" * 32)]  # fmt: skip


def rig_link(site, rig: str) -> PgLink:
    b = site.add_rig(rig)
    link = PgLink(
        PostgresLink(host="localhost", port=site.pg.port, database=site.settings.postgres.database,
                     password_file=str(b.file("postgres.password"))),
        rig,
        str(b.file("ca.crt")),
    )  # fmt: skip
    return link


def ev(pos: int, rig: str = "rigS", type_: str = "fgc.error.v1") -> StoreRow:
    env = {"id": f"{rig}-{pos}", "data": {"service": "x", "code": "handler.exception", "message": "m"}}
    payload = json.dumps(env).encode()
    return StoreRow(pos, f"{rig}-{pos}", type_, f"fgc/{rig}/x", pos, "2026-12-13T02:45:40.123Z", payload)


def test_a_batch_is_one_transaction_once_by_key_and_advances_the_lane(site):
    link = rig_link(site, "rigS")
    assert link.connect() == {"events": 0, "telemetry": 0}
    assert link.ship("events", [ev(1), ev(2), ev(3)]) == 3
    assert link.ship("events", [ev(2), ev(3), ev(4)]) == 1  # the copies are dropped by key
    assert link.connect()["events"] == 4
    with psycopg.connect(site.pg.owner_dsn()) as conn:
        n = conn.execute("SELECT count(*), count(DISTINCT event_id) FROM events WHERE rig = 'rigS'").fetchone()
        progress = conn.execute("SELECT lane, last_pos, events FROM uplink_progress WHERE rig = 'rigS'").fetchall()
    assert n == (4, 4)
    assert progress == [("events", 4, 4)]
    link.close()


def test_a_rig_role_inserts_only_its_own_rows_and_reads_only_its_own_progress(site):
    a, b = rig_link(site, "rigT"), rig_link(site, "rigU")
    a.connect()
    b.connect()
    b.ship("events", [ev(1, "rigU")])
    forged = StoreRow(9, "forged", "fgc.error.v1", "fgc/rigU/x", 1, "2026-12-13T02:45:40.123Z", b'{"data":{}}')
    a.rig = "rigU"  # rigT's role pretending to be rigU
    with pytest.raises(psycopg.errors.InsufficientPrivilege):
        a.ship("events", [forged])
    a.rig = "rigT"
    assert a.connect() == {"events": 0, "telemetry": 0}  # rigU's progress is invisible to rigT
    assert a.conn is not None
    with pytest.raises(psycopg.errors.InsufficientPrivilege):
        a.conn.execute("SELECT count(*) FROM events")
    a.conn.rollback()
    with psycopg.connect(site.pg.owner_dsn()) as conn:
        assert conn.execute("SELECT count(*) FROM events WHERE event_id = 'forged'").fetchone()[0] == 0
    assert STAGING_COLUMNS[0] == "rig"
    a.close()
    b.close()
