"""The events link: one PostgreSQL connection as the rig's own role, one transaction a batch.

A batch is COPYed into the session's temporary staging table and moved by the site's
fgc_ingest_staging() into events (ON CONFLICT (rig, event_id, time) DO NOTHING) and the catalog, with
the lane's cursor advanced, all in one transaction: a crash or a cut link at any instant either
commits all of it or none, and a batch sent again after an unknown outcome inserts nothing twice.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import psycopg

from fgc_common.config import ConfigError
from fgc_common.site_registry import INGEST_FUNCTION, LANES, STAGING_COLUMNS, STAGING_TABLE, rig_role

from .config import PostgresLink
from .core import StoreRow, copy_text, staging_row

log = logging.getLogger("fgc.uplink.pg_link")

STAGING_DDL = (
    f"CREATE TEMP TABLE IF NOT EXISTS {STAGING_TABLE} (rig text, event_id text, type text, source text, "
    "sequence bigint, time timestamptz, store_pos bigint, data jsonb) ON COMMIT DELETE ROWS"
)
COPY = f"COPY {STAGING_TABLE} ({', '.join(STAGING_COLUMNS)}) FROM STDIN"

# the link's fault, not the data's: retried with backoff (psycopg's OperationalError covers a refused or
# lost connection, an admin shutdown, a statement timeout)
LINK_ERRORS = (psycopg.OperationalError, psycopg.errors.AdminShutdown, OSError)


def _read(path: str, what: str) -> str:
    try:
        return Path(path).read_text().strip()
    except OSError as exc:
        raise ConfigError(f"[uplink.postgres] {what} {path!r}: {exc}") from None


class PgLink:
    def __init__(self, settings: PostgresLink, rig: str, ca_file: str):
        self.s = settings
        self.rig = rig
        self.ca_file = ca_file
        self.user = settings.user or rig_role(rig)
        self.conn: psycopg.Connection | None = None

    def dsn(self) -> str:
        password = _read(self.s.password_file, "password_file") if self.s.password_file else None
        return psycopg.conninfo.make_conninfo(
            host=self.s.host, port=self.s.port, dbname=self.s.database, user=self.user, password=password,
            sslmode="verify-full" if self.ca_file else "require", sslrootcert=self.ca_file or None,
            connect_timeout=self.s.connect_timeout_s, application_name=f"fgc-uplink-{self.rig}",
            keepalives=1, keepalives_idle=10, keepalives_interval=5, keepalives_count=3,
            options=f"-c statement_timeout={self.s.statement_timeout_s * 1000}",
        )  # fmt: skip

    def connect(self) -> dict[str, int]:
        """Open the connection and read the site's cursors (lane -> last store position it holds)."""
        self.close()
        conn = psycopg.connect(self.dsn(), autocommit=False)
        try:
            conn.execute(STAGING_DDL)
            rows = conn.execute("SELECT lane, last_pos FROM uplink_progress WHERE rig = %s", (self.rig,)).fetchall()
            conn.commit()
        except BaseException:
            conn.close()
            raise
        self.conn = conn
        cursors = dict.fromkeys(LANES, 0)
        cursors.update({lane: int(pos) for lane, pos in rows})
        return cursors

    def stage(self, rows: Sequence[StoreRow]) -> bytes:
        """A batch as the COPY text ship() sends (the service makes it while the previous batch ships)."""
        return copy_text(staging_row(self.rig, r) for r in rows)

    def ship(self, lane: str, rows: Sequence[StoreRow], block: bytes | None = None) -> int:
        """One batch, one transaction; returns how many of its events the site did not hold yet.
        `block`: the batch as stage() made it, else made here."""
        conn = self.conn
        if conn is None:
            raise psycopg.OperationalError("not connected")
        if block is None:
            block = self.stage(rows)
        try:
            with conn.cursor() as cur:
                with cur.copy(COPY) as copy:
                    copy.write(block)
                cur.execute(f"SELECT {INGEST_FUNCTION}(%s, %s)", (lane, rows[-1].pos))
                got = cur.fetchone()
            conn.commit()
        except BaseException:
            try:
                conn.rollback()
            except Exception:
                self.close()
            raise
        return int(got[0]) if got else 0

    def close(self) -> None:
        if self.conn is not None:
            try:
                self.conn.close()
            except Exception:
                pass
            self.conn = None
