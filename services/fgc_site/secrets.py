"""The site's own secrets (PostgreSQL passwords, the S3 admin keys): made once, kept 0600 under <dir>/secrets."""

from __future__ import annotations

from fgc_common.provision import new_password, private_dir, write_private

from .config import SiteSettings


def secret(site: SiteSettings, name: str) -> str:
    """The secret `name`, made on first use."""
    d = private_dir(site.path("secrets"))
    path = d / name
    if not path.is_file():
        write_private(path, new_password() + "\n")
    return path.read_text().strip()
