"""The site's command line: `python -m fgc_site up | migrate | add-rig RIG | status` (docs/fleet.md).

up          the CA, PostgreSQL (initdb once, migrations), SeaweedFS, the central broker, the site
            dashboard; until Ctrl-C (--part postgres|seaweedfs|mosquitto: only those, as each container of
            the compose profile does; no dashboard then)
ready PART  exit 0 when that part answers on its port (the compose health check)
migrate     apply the migrations not yet applied (the site's PostgreSQL must be up)
add-rig R   rig R's PostgreSQL role, S3 identity and bridge user, and its bundle (the site must be up)
status      what runs where, and every rig's progress
"""

from __future__ import annotations

import signal
import sys
import threading

import psycopg
import typer

from fgc_common.config import ConfigError
from fgc_common.logs import setup_logging
from fgc_common.site_registry import operator_user

from .config import load_operators, load_site, site_config_path
from .migrate import migrate as run_migrations
from .procs import Proc, listening
from .site import PARTS, Site

app = typer.Typer(add_completion=False, help=__doc__.split("\n")[0])
CONFIG = typer.Option(None, "--config", help="site TOML (default $FGC_SITE_CONFIG or config/site.toml)")


def _site(config: str | None) -> Site:
    try:
        settings = load_site(config)
        accounts = load_operators(site_config_path(config))  # the rest of [dashboard]: the dashboard's own
        operators = {operator_user(a.name): a.rigs for a in accounts}
        return Site(settings, operators=operators)
    except ConfigError as exc:
        typer.echo(f"fgc-site: {exc}", err=True)
        raise typer.Exit(2) from None


@app.command()
def up(
    config: str | None = CONFIG,
    rig: list[str] = typer.Option([], help="also add these rigs"),
    part: list[str] = typer.Option([], help=f"only these servers, of {', '.join(PARTS)} (default all)"),
    dashboard: bool = typer.Option(True, help="start the site dashboard ([dashboard], python -m site_dashboard)"),
) -> None:
    """Start every server of the site and keep them running until Ctrl-C (or SIGTERM)."""
    setup_logging("INFO", "text")
    site = _site(config)
    unknown = sorted(set(part) - set(PARTS))
    if unknown:
        typer.echo(f"fgc-site: unknown part(s) {unknown}; the parts are {', '.join(PARTS)}", err=True)
        raise typer.Exit(2)
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    # SIGHUP: a rig was added elsewhere (another container's `add-rig`): the broker rereads its users
    reload = threading.Event()
    signal.signal(signal.SIGHUP, lambda *_: reload.set())
    site.start(part or PARTS)
    for name in rig:
        b = site.add_rig(name)
        typer.echo(f"rig {name}: bundle in {b.dir} (its [uplink] table: {b.file('uplink.toml')})")
    if dashboard and not part:  # one part a container: the dashboard is not one of them
        path = site_config_path(config).absolute()
        proc = Proc("site-dashboard", [sys.executable, "-m", "site_dashboard", "--config", str(path)],
                    site.settings.path("logs", "site-dashboard.log")).start()  # fmt: skip
        site.extra.append(proc)
        typer.echo(f"site dashboard: log {proc.log_path}")
    s = site.settings
    typer.echo(
        f"site {s.name} up: PostgreSQL {s.host}:{site.pg.port}, S3 {site.weed.https_endpoint}, "
        f"central broker TLS {s.host}:{site.broker.tls_port}; logs in {s.path('logs')}; Ctrl-C stops"
    )
    try:
        while not done.wait(1.0):
            if reload.is_set():
                reload.clear()
                site.reload()
            dead = [p.name for p in site.processes() if not p.running]
            if dead:
                typer.echo(f"fgc-site: {', '.join(dead)} exited; stopping the site", err=True)
                break
    finally:
        site.stop()


@app.command()
def ready(part: str = typer.Argument(..., help=f"one of {', '.join(PARTS)}"), config: str | None = CONFIG) -> None:
    """Exit 0 when the part's client-facing port answers (the compose health check)."""
    site = _site(config)
    s = site.settings
    ports = {"postgres": site.pg.port, "seaweedfs": site.weed.ports["s3_https"], "mosquitto": site.broker.tls_port}
    if part not in ports:
        typer.echo(f"fgc-site: unknown part {part!r}; the parts are {', '.join(PARTS)}", err=True)
        raise typer.Exit(2)
    if not listening(s.host, ports[part]):
        typer.echo(f"fgc-site: {part} does not answer on {s.host}:{ports[part]}", err=True)
        raise typer.Exit(1)


@app.command()
def migrate(config: str | None = CONFIG) -> None:
    """Apply every migration not yet applied."""
    site = _site(config)
    done = run_migrations(site.pg)
    typer.echo(f"applied: {', '.join(done) or 'nothing (current)'}")


@app.command("add-rig")
def add_rig(name: str, config: str | None = CONFIG) -> None:
    """Rig NAME's role, S3 identity, bridge user and bundle, in one command."""
    site = _site(config)
    try:
        b = site.add_rig(name)
    except ValueError as exc:
        typer.echo(f"fgc-site: {exc}", err=True)
        raise typer.Exit(2) from None
    except psycopg.OperationalError as exc:
        typer.echo(f"fgc-site: the site's PostgreSQL is not reachable (make site first): {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"rig {name}: role {b.role}, S3 key {b.s3_access_key}, bridge user {b.bridge_user}")
    typer.echo(f"bundle: {b.dir} — put {b.file('uplink.toml')} into the rig's TOML and copy the files beside it")


@app.command()
def status(config: str | None = CONFIG) -> None:
    """Every rig's progress per lane, as the site holds it."""
    site = _site(config)
    with psycopg.connect(site.pg.owner_dsn()) as conn:
        rows = conn.execute(
            "SELECT r.rig, p.lane, p.last_pos, p.events, p.updated_at FROM rigs r "
            "LEFT JOIN uplink_progress p USING (rig) ORDER BY 1, 2"
        ).fetchall()
    for r in rows:
        typer.echo("  ".join("-" if v is None else str(v) for v in r))


def main() -> None:
    sys.exit(app())
