"""Schema migrations: SQL files in services/fgc_site/migrations, applied in order by yoyo-migrations.

Each file runs in one transaction as the owner role `fgc_site`; yoyo records what it applied (its
_yoyo_* tables), so `migrate` on a current database does nothing and on an older one applies the rest.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import quote

from yoyo import get_backend, read_migrations

from fgc_common.site_registry import PARTITIONS_AHEAD_MONTHS, SITE_OWNER

from .postgres import Postgres
from .secrets import secret

log = logging.getLogger("fgc.fgc_site.migrate")

MIGRATIONS = Path(__file__).resolve().parent / "migrations"


def backend_url(pg: Postgres) -> str:
    s = pg.site
    password = quote(secret(s, f"postgres-{SITE_OWNER}"), safe="")
    ca = quote(str(s.path("tls", "ca.crt")), safe="")
    return (
        f"postgresql+psycopg://{SITE_OWNER}:{password}@{s.host}:{pg.port}/{s.postgres.database}"
        f"?sslmode=verify-full&sslrootcert={ca}"
    )


def migration_ids() -> list[str]:
    return [m.id for m in read_migrations(str(MIGRATIONS))]


@contextmanager
def _backend(pg: Postgres) -> Iterator[Any]:
    """yoyo's backend, its connection closed afterwards (yoyo leaves it open: one idle session a call)."""
    backend = get_backend(backend_url(pg))
    try:
        yield backend
    finally:
        backend.connection.close()


def applied(pg: Postgres) -> list[str]:
    with _backend(pg) as backend:
        migrations = read_migrations(str(MIGRATIONS))
        return [m.id for m in migrations if backend.is_applied(m)]


def migrate(pg: Postgres, upto: str | None = None) -> list[str]:
    """Apply every migration not yet applied (up to and including `upto`); returns their ids."""
    migrations = read_migrations(str(MIGRATIONS))
    if upto is not None:
        ids = [m.id for m in migrations]
        if upto not in ids:
            raise ValueError(f"no migration {upto!r}; have {ids}")
        migrations = migrations[: ids.index(upto) + 1]
    with _backend(pg) as backend, backend.lock():
        todo = backend.to_apply(migrations)
        backend.apply_migrations(todo)
    done = [m.id for m in todo]
    for m in done:
        log.info("applied migration %s", m)
    ensure_partitions(pg)
    return done


def ensure_partitions(pg: Postgres, months_ahead: int = PARTITIONS_AHEAD_MONTHS) -> int:
    import psycopg

    with psycopg.connect(pg.owner_dsn(), autocommit=True) as conn:
        row = conn.execute("SELECT fgc_ensure_partitions(%s)", (months_ahead,)).fetchone()
    return int(row[0]) if row else 0
