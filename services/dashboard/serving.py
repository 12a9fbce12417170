"""How the dashboards listen: TLS whenever they are reachable beyond loopback (the operator's password and
session cookie never cross the field network in clear), which Host names they answer to, and the HTTP
server itself (bound up front, stopped within a bound)."""

from __future__ import annotations

import ipaddress
import logging
import os
import socket
import ssl
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import uvicorn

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


SHUTDOWN_S = 3.0  # how long requests in flight get to finish on stop, before the server is forced down


def _drop_color_message(record: logging.LogRecord) -> bool:
    """uvicorn attaches an ANSI-coloured copy of each message, which the fgc log format would print as an extra."""
    record.__dict__.pop("color_message", None)
    return True


class HttpServer:
    """uvicorn in a thread of its own, on a socket bound in the constructor: a taken or invalid address fails
    the service's start with a message, not a thread later. One for the rig's dashboard and the site's."""

    def __init__(self, host: str, port: int) -> None:
        sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            raise RuntimeError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
        sock.listen(128)
        sock.set_inheritable(True)
        self._sock = sock
        self.port: int = sock.getsockname()[1]
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None

    def run(self, app: Any, *, name: str, max_connections: int, tls: TlsPair | None) -> None:
        config = uvicorn.Config(
            app,
            log_config=None,
            access_log=False,
            timeout_graceful_shutdown=int(SHUTDOWN_S),
            lifespan="off",
            limit_concurrency=max_connections,  # beyond: 503, not another thread and socket
            ssl_certfile=str(tls.cert) if tls else None,
            ssl_keyfile=str(tls.key) if tls else None,
            server_header=False,
        )
        logging.getLogger("uvicorn.error").addFilter(_drop_color_message)
        server = self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=lambda: server.run(sockets=[self._sock]), name=name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Requests in flight get SHUTDOWN_S to finish, then the server is forced down."""
        if self._server is None or self._thread is None:
            self._sock.close()
            return
        self._server.should_exit = True
        self._thread.join(SHUTDOWN_S + 2)
        if self._thread.is_alive():
            self._server.force_exit = True
            self._thread.join(2)
