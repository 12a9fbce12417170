"""Which broker user a client is and which password it presents: the one resolver every Python client uses.

[broker] `username` "" means the service's own name, so each service is its own broker user. The
password comes from `password` (discouraged: it sits in the config), else `password_file`, else
`<credentials_dir>/<username>.password` when that file exists (what `make credentials` writes). The
broker binds each connection's client id to its user (docs/security.md), so a service that runs as
several replicas (the encoder-worker) needs one user per replica: `claim_slot` gives each replica a
distinct, stable identity from a pool of users, each held by an flock on its password file.
"""

from __future__ import annotations

import fcntl
import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from . import registry
from .config import BrokerSettings, ConfigError

log = logging.getLogger("fgc.common.credentials")

PASSWORD_SUFFIX = ".password"
SLOT_NAME = registry.INSTANCE_PATTERN[1:-1]  # unanchored: a part of the file-name pattern below


@dataclass(frozen=True)
class Identity:
    """A broker user and its password; `source` says where the password came from (for logs, never the secret)."""

    username: str
    password: str | None = field(repr=False)
    source: str


def password_path(broker: BrokerSettings, username: str) -> Path:
    """The password file the contract names for `username` (whether or not it exists)."""
    if broker.password_file:
        return Path(broker.password_file)
    return Path(broker.credentials_dir) / f"{username}{PASSWORD_SUFFIX}"


def read_password(path: Path) -> str:
    """The password a file holds (surrounding whitespace and the newline stripped); ConfigError if unusable."""
    try:
        text = path.read_text(encoding="utf-8").strip()
    except OSError as exc:
        raise ConfigError(f"broker password file {path}: {exc.strerror or exc}") from None
    if not text:
        raise ConfigError(f"broker password file {path} is empty")
    mode = path.stat().st_mode
    if mode & 0o077:
        log.warning("broker password file %s is readable by others (mode %o): chmod 600 it", path, mode & 0o777)
    return text


def resolve(broker: BrokerSettings, service: str) -> Identity:
    """The user and password a client named `service` connects with, per the [broker] contract."""
    username = broker.username or service
    secret = broker.password.get_secret_value()
    if secret:
        return Identity(username, secret, "[broker] password")
    path = password_path(broker, username)
    if broker.password_file or path.is_file():
        return Identity(username, read_password(path), str(path))
    return Identity(username, None, f"nowhere ({path} does not exist)")


class Slot:
    """One identity of a pool (`<role>_<instance>`), held by an exclusive flock for the life of the process.

    The lock is taken on the identity's password file itself (read-only is enough, and replicas that
    mount the same file share the lock); without a password file, on `<lock_dir>/<role>_<instance>.lock`.
    The kernel releases it when the process dies, so a crashed replica's identity is free again at once
    and its restart (or another replica) resumes that identity's persistent session.
    """

    def __init__(self, role: str, instance: str, lock_path: Path, fd: int):
        self.role = role
        self.instance = instance
        self.lock_path = lock_path
        self._fd: int | None = fd

    @property
    def username(self) -> str:
        return f"{self.role}_{self.instance}"

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __repr__(self) -> str:
        return f"Slot({self.username!r}, lock={str(self.lock_path)!r})"


def _try_lock(path: Path, create: bool) -> int | None:
    flags = (os.O_RDWR | os.O_CREAT) if create else os.O_RDONLY
    fd = os.open(path, flags | os.O_CLOEXEC, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def pool(broker: BrokerSettings, role: str) -> list[str]:
    """The instances of `role` whose password files are in credentials_dir, numbers first in numeric order."""
    pattern = re.compile(rf"^{re.escape(role)}_({SLOT_NAME}){re.escape(PASSWORD_SUFFIX)}$")
    try:
        names = os.listdir(broker.credentials_dir)
    except OSError:
        return []
    found = [m.group(1) for m in map(pattern.match, names) if m]
    return sorted(found, key=lambda s: (not s.isdigit(), int(s) if s.isdigit() else 0, s))


def _lock(broker: BrokerSettings, role: str, instance: str, lock_dir: Path) -> tuple[Path, int | None]:
    secret = password_path(broker, f"{role}_{instance}")
    if not broker.password_file and secret.is_file():
        return secret, _try_lock(secret, create=False)
    lock_dir.mkdir(parents=True, exist_ok=True)
    path = lock_dir / f"{role}_{instance}.lock"
    return path, _try_lock(path, create=True)


def claim_slot(broker: BrokerSettings, role: str, lock_dir: Path, instance: str = "", fallback: int = 16) -> Slot:
    """A distinct identity for one replica of `role` (`lock_dir`: a directory all replicas share, used
    only for identities without a password file).

    `instance` given (or [broker] username `<role>_<instance>`): exactly that identity, ConfigError if
    another process holds it. Otherwise the first free instance of the pool `make credentials`
    provisioned; with no pool files (credentials from elsewhere), the first free of 0..fallback-1.
    """
    if broker.username and not instance:
        instance = broker.username.removeprefix(f"{role}_")
    if instance:
        path, fd = _lock(broker, role, instance, lock_dir)
        if fd is None:
            raise ConfigError(f"{role} instance {instance!r} is already running (another process holds {path})")
        return Slot(role, instance, path, fd)
    candidates = pool(broker, role) or [str(i) for i in range(fallback)]
    for candidate in candidates:
        path, fd = _lock(broker, role, candidate, lock_dir)
        if fd is not None:
            return Slot(role, candidate, path, fd)
    raise ConfigError(
        f"every {role} identity is taken ({', '.join(f'{role}_{c}' for c in candidates)}): "
        f"more replicas than users; provision more ([mosquitto] {role}_instances, then make credentials)"
    )
