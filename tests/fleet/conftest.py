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
from tests.fixtures.broker import free_port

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
    s = make_site(site_root())
    s.start()
    yield s
    s.stop()
    if not os.environ.get("FGC_KEEP_SITE"):
        shutil.rmtree(s.settings.root, ignore_errors=True)


def site_root() -> Path:
    """Not under pytest's tmp_path (0700 as root): PostgreSQL runs as the postgres user and must reach it."""
    root = Path(tempfile.mkdtemp(prefix="fgc-site-"))
    root.chmod(0o755)
    return root
