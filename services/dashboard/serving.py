"""How the dashboard listens: TLS whenever it is reachable beyond loopback (the operator's password and
session cookie never cross the field network in clear), and which Host names it answers to."""

from __future__ import annotations

import ipaddress
import os
import socket
import ssl
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fgc_common.config import ConfigError, ServiceConfig

from .config import DashboardSettings, _other_table, is_loopback

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")


@dataclass(frozen=True)
class TlsPair:
    cert: Path
    key: Path


def _where(cfg: ServiceConfig[Any]) -> str:
    return f"{cfg.path} [dashboard]"


def resolve_tls(cfg: ServiceConfig[DashboardSettings]) -> TlsPair | None:
    """The certificate and key to serve with, checked by loading them; None for plain HTTP (loopback only).

    ConfigError (exit 2) when the dashboard would listen beyond loopback without a usable pair: it
    refuses to start rather than take the login in clear.
    """
    s = cfg.service
    if s.tls_key and not s.tls_cert:
        raise ConfigError(f"{_where(cfg)}: tls_key without tls_cert")
    if s.tls_cert:
        cert = Path(s.tls_cert)
        key = Path(s.tls_key) if s.tls_key else cert.with_name("server.key")
    elif is_loopback(s.host):
        return None
    else:
        from fgc_common.provision import MosquittoSettings

        tls_dir = Path(_other_table(cfg, "mosquitto", MosquittoSettings).tls_dir)
        cert, key = tls_dir / "server.crt", tls_dir / "server.key"
    for p in (cert, key):
        if not p.is_file():
            raise ConfigError(
                f"{_where(cfg)}: host {s.host!r} is reachable beyond loopback, so the dashboard serves only "
                f"HTTPS, but {p} does not exist: run `make certs`, or set tls_cert and tls_key "
                f"(or listen on 127.0.0.1)"
            )
    try:
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(cert, key)
    except (OSError, ssl.SSLError) as exc:
        raise ConfigError(f"{_where(cfg)}: cannot use the TLS pair {cert}, {key}: {exc}") from None
    return TlsPair(cert.absolute(), key.absolute())


def site_tls(host: str, cert: str, key: str, default_dir: Path, where: str) -> TlsPair | None:
    """The pair a dashboard listening on `host` serves with: the configured one, else beyond loopback the
    pair in default_dir (server.crt, server.key); None on loopback without one (plain HTTP). ConfigError
    when it would listen beyond loopback without a usable pair."""
    if key and not cert:
        raise ConfigError(f"{where}: tls_key without tls_cert")
    if cert:
        pair = TlsPair(Path(cert), Path(key) if key else Path(cert).with_name("server.key"))
    elif is_loopback(host):
        return None
    else:
        pair = TlsPair(default_dir / "server.crt", default_dir / "server.key")
    for p in (pair.cert, pair.key):
        if not p.is_file():
            raise ConfigError(
                f"{where}: host {host!r} is reachable beyond loopback, so the dashboard serves only HTTPS, "
                f"but {p} does not exist: set tls_cert and tls_key (or listen on 127.0.0.1)"
            )
    try:
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(pair.cert, pair.key)
    except (OSError, ssl.SSLError) as exc:
        raise ConfigError(f"{where}: cannot use the TLS pair {pair.cert}, {pair.key}: {exc}") from None
    return TlsPair(pair.cert.absolute(), pair.key.absolute())


def cert_names(cert: Path) -> list[str]:
    """The DNS names and IP addresses a certificate is valid for (its subjectAltName), by openssl."""
    try:
        out = subprocess.run(
            ["openssl", "x509", "-in", str(cert), "-noout", "-ext", "subjectAltName"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    names = []
    for item in out.replace("\n", ",").split(","):
        kind, _, value = item.strip().partition(":")
        if kind in ("DNS", "IP Address") and value:
            names.append(value.strip())
    return names


def allowed_hosts(configured: list[str], host: str, tls: TlsPair | None) -> list[str]:
    """Host header values answered: configured, or loopback, the bind address, the names of the TLS
    certificate (those operators type) and, bound to every address, this machine's names. A page
    fetched through a rebound DNS name gets 400."""
    if configured:
        return list(configured)
    hosts = list(LOOPBACK_NAMES)
    if tls is not None:
        hosts += cert_names(tls.cert)
    try:
        wildcard = ipaddress.ip_address(host).is_unspecified
    except ValueError:
        wildcard = False
    if not wildcard:
        hosts.append(host)
    else:
        for name in (socket.gethostname(), socket.getfqdn(), os.environ.get("HOSTNAME", "")):
            if name:
                hosts.append(name)
    return sorted({h.lower() for h in hosts})
