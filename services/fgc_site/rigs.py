"""One command for one rig: its PostgreSQL role (row-level security), its S3 identity, its bridge user, its bundle.

`add_rig` is idempotent: run again, it keeps the secrets it made (so a rig already shipping is not
locked out) and re-applies the grants. The bundle in <site dir>/rigs/<rig>/ holds what the rig
needs and nothing of any other rig: the site's CA, the three secrets, and the [uplink] table (with
the bridge block's settings) to put into the rig's TOML.
"""

from __future__ import annotations

import secrets as pysecrets
import shutil
from dataclasses import dataclass
from pathlib import Path

import psycopg
from psycopg import sql

from fgc_common.provision import private_dir, write_private
from fgc_common.site_registry import RIG_GROUP, RIG_NAME, bridge_user, rig_role

from .central_broker import CentralBroker
from .config import SiteSettings
from .postgres import Postgres
from .seaweed import Seaweed


@dataclass(frozen=True)
class RigBundle:
    rig: str
    dir: Path
    role: str
    s3_access_key: str
    bridge_user: str

    def file(self, name: str) -> Path:
        return self.dir / name

    def read(self, name: str) -> str:
        return (self.dir / name).read_text().strip()


def _kept(path: Path, make) -> str:
    if not path.is_file():
        write_private(path, make() + "\n")
    return path.read_text().strip()


def add_rig(site: SiteSettings, rig: str, pg: Postgres, weed: Seaweed, broker: CentralBroker) -> RigBundle:
    if not RIG_NAME.match(rig):
        raise ValueError(f"{rig!r} is not a rig name (letters, digits, _ and -, at most 32)")
    d = private_dir(site.path("rigs", rig))
    role = rig_role(rig)
    pg_password = _kept(d / "postgres.password", lambda: pysecrets.token_urlsafe(32))
    access_key = _kept(d / "s3.access_key", lambda: "fgc" + pysecrets.token_hex(8))
    secret_key = _kept(d / "s3.secret_key", lambda: pysecrets.token_urlsafe(30))
    shutil.copy(site.path("tls", "ca.crt"), d / "ca.crt")

    with psycopg.connect(pg.owner_dsn(), autocommit=True) as conn:
        exists = conn.execute("SELECT 1 FROM pg_roles WHERE rolname = %s", (role,)).fetchone()
        verb = sql.SQL("ALTER" if exists else "CREATE")
        conn.execute(
            sql.SQL("{} ROLE {} LOGIN INHERIT PASSWORD {}").format(verb, sql.Identifier(role), sql.Literal(pg_password))
        )
        conn.execute(sql.SQL("GRANT {} TO {}").format(sql.Identifier(RIG_GROUP), sql.Identifier(role)))
        conn.execute(
            "INSERT INTO rigs (rig, role) VALUES (%s, %s) ON CONFLICT (rig) DO UPDATE SET role = excluded.role",
            (rig, role),
        )
    weed.add_identity(rig, access_key, secret_key)
    user = bridge_user(rig)
    bridge_password = broker.ensure_user(user)
    write_private(d / "bridge.password", bridge_password + "\n")
    broker.reload()
    bundle = RigBundle(rig, d, role, access_key, user)
    write_private(d / "uplink.toml", uplink_table(site, bundle, pg, weed, broker), mode=0o644)
    return bundle


def uplink_table(site: SiteSettings, b: RigBundle, pg: Postgres, weed: Seaweed, broker: CentralBroker) -> str:
    """The [uplink] table for this rig's TOML (paths to the bundle's files; copy them to the rig)."""
    host = site.tls_hosts[0] if site.tls_hosts else site.host
    return f"""# [uplink] for rig {b.rig}, made by `fgc-site add-rig {b.rig}` (docs/fleet.md): put it in the rig's TOML
[uplink]
site = "{site.name}"
ca_file = "{b.file("ca.crt")}"

[uplink.postgres]
host = "{host}"
port = {pg.port}
database = "{site.postgres.database}"
user = "{b.role}"
password_file = "{b.file("postgres.password")}"

[uplink.s3]
endpoint = "{weed.https_endpoint}"
bucket = "{site.seaweedfs.bucket}"
access_key_file = "{b.file("s3.access_key")}"
secret_key_file = "{b.file("s3.secret_key")}"

[uplink.bridge]
host = "{host}"
port = {broker.tls_port}
user = "{b.bridge_user}"
password_file = "{b.file("bridge.password")}"
"""
