"""A real site for the fleet tests: PostgreSQL 15, SeaweedFS (master, three volume servers, filer, S3) and
the central Mosquitto, each on free loopback ports, data under one temporary directory per session."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from fgc_site.config import SiteSettings
from fgc_site.site import Site
from tests.harness.broker import free_port

PG_BIN = Path("/usr/lib/postgresql/15/bin")


def site_missing() -> str | None:
    if not (PG_BIN / "postgres").is_file():
        return "PostgreSQL 15 is not installed (deploy/scripts/setup-site.sh)"
    from fgc_site.procs import StartError
    from fgc_site.seaweed import weed_binary

    try:
        weed_binary()
    except StartError as exc:
        return str(exc)
    if not shutil.which("mosquitto") and not Path("/usr/sbin/mosquitto").exists():
        return "mosquitto is not installed"
    return None


def make_site(root: Path) -> Site:
    volumes = [free_port() for _ in range(3)]
    settings = SiteSettings(
        dir=str(root),
        postgres={"port": free_port()},
        seaweedfs={"master_port": free_port(), "volume_ports": volumes, "filer_port": free_port(),
                   "s3_port": free_port(), "s3_https_port": free_port(), "volume_size_limit_mb": 16},
        mosquitto={"port": free_port(), "tls_port": free_port()},
    )  # fmt: skip
    grpc = {name: free_port() for name in ["master", "filer", "s3", "s3_https"] + [f"volume{i}" for i in range(3)]}
    return Site(settings, {f"{k}_grpc": v for k, v in grpc.items()})


@pytest.fixture(scope="session")
def site(tmp_path_factory):
    reason = site_missing()
    if reason:
        pytest.skip(reason)
    s = start_site()
    yield s
    s.stop()
    if not os.environ.get("FGC_KEEP_SITE"):
        shutil.rmtree(s.settings.root, ignore_errors=True)


def start_site(attempts: int = 3) -> Site:
    """A site on free ports, started; tried again on fresh ports when one was taken meanwhile (other
    processes on this machine take free ports too)."""
    from fgc_site.procs import StartError

    for attempt in range(attempts):
        s = make_site(site_root())
        try:
            return s.start()
        except StartError:
            shutil.rmtree(s.settings.root, ignore_errors=True)
            if attempt == attempts - 1:
                raise
    raise AssertionError("unreachable")


def site_root() -> Path:
    """Not under pytest's tmp_path (0700 as root): PostgreSQL runs as the postgres user and must reach it."""
    root = Path(tempfile.mkdtemp(prefix="fgc-site-"))
    root.chmod(0o755)
    return root


ROWS: list = []


@pytest.fixture
def toxi(tmp_path):
    from .toxiproxy import Toxiproxy, toxiproxy_binary

    if toxiproxy_binary() is None:
        pytest.skip("toxiproxy-server not installed (deploy/scripts/setup-site.sh)")
    t = Toxiproxy(tmp_path / "toxiproxy")
    yield t
    t.stop()


@pytest.fixture(scope="session")
def fleet_cameras(tmp_path_factory):
    """Two cameras a rig for two rigs, at 127.0.<FGC_TEST_NET>.81-82 and .91-92 (apart from the faults')."""
    from tests.harness.fake_cameras import start_fake_cameras

    logdir = tmp_path_factory.mktemp("fleet-cameras")
    a = start_fake_cameras(2, first=81, serial_prefix="FLEET-A-", logdir=logdir)
    b = start_fake_cameras(2, first=91, serial_prefix="FLEET-B-", logdir=logdir)
    yield [list(a), list(b)]
    a.stop_all()
    b.stop_all()


@pytest.fixture
def fleet(site, toxi, fleet_cameras, tmp_path):
    """make(rig_name, index, **uplink) -> a FleetRig not yet started; all are stopped at teardown."""
    from .rig import FleetRig

    made: list = []

    def make(rig: str, index: int = 0, uplink: dict | None = None, **kw):
        r = FleetRig(tmp_path / rig, fleet_cameras[index], site, toxi, rig, uplink, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.stop()


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if ROWS:
        from .rig import format_table

        terminalreporter.write_sep("=", "fleet: every rig's events and images at the site, once")
        terminalreporter.write_line(format_table(ROWS))
