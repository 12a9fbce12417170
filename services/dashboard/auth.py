"""Operator login: the password file, signed session cookies, the CSRF checks and a failed-login limit.

Security model (docs/dashboard.md): the cookie is signed (itsdangerous, key derived from the password,
so changing the password ends every session), HttpOnly and SameSite=Strict; every state-changing
request must also carry an Origin (or Referer) of this very host and the session's CSRF token in the
X-CSRF-Token header (double submit: a page of another origin can neither read the token nor forge
the header). API clients may instead send `Authorization: Bearer <password>`, which a browser never
adds by itself, so it needs no CSRF check.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import secrets
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from itsdangerous import BadSignature, URLSafeTimedSerializer

log = logging.getLogger("fgc.dashboard.auth")

COOKIE = "fgc_session"
CSRF_HEADER = "x-csrf-token"
MAX_FAILURES = 10  # failed logins within FAILURE_WINDOW_S before logins are refused for a while
FAILURE_WINDOW_S = 60.0


def load_or_create_password(path: str | os.PathLike) -> str:
    """The login password from its file; on first start a new random one, written with mode 0600 and
    logged once with its path (the operator reads it there, or from this log line)."""
    p = Path(path)
    if p.is_file():
        text = p.read_text(encoding="utf-8").strip()
        if len(text) < 8:
            raise ValueError(f"{p}: the dashboard login password must have at least 8 characters")
        return text
    p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    password = secrets.token_urlsafe(18)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(password + "\n")
    log.warning("generated the dashboard operator login password in %s (mode 0600): %s", p, password)
    return password


@dataclass(frozen=True)
class Session:
    user: str
    csrf: str


class Sessions:
    def __init__(self, password: str, max_age_s: int):
        self._password = password
        self.max_age_s = max_age_s
        key = hashlib.sha256(b"fgc-dashboard-session\0" + password.encode()).hexdigest()
        self._signer = URLSafeTimedSerializer(key, salt="fgc-session")

    def check_password(self, given: str) -> bool:
        return hmac.compare_digest(given.encode(), self._password.encode())

    def issue(self, user: str = "operator") -> tuple[str, Session]:
        s = Session(user, secrets.token_urlsafe(24))
        return self._signer.dumps({"u": s.user, "c": s.csrf}), s

    def read(self, cookie: str | None) -> Session | None:
        if not cookie:
            return None
        try:
            d = self._signer.loads(cookie, max_age=self.max_age_s)
        except BadSignature:  # also SignatureExpired
            return None
        if not isinstance(d, dict) or not isinstance(d.get("u"), str) or not isinstance(d.get("c"), str):
            return None
        return Session(d["u"], d["c"])


def same_origin(origin: str | None, referer: str | None, host: str | None) -> bool:
    """True if the request's Origin (or, without one, its Referer) names the host it was sent to."""
    if not host:
        return False
    claimed = origin if origin and origin != "null" else referer
    if not claimed:
        return False
    parts = urlsplit(claimed)
    return parts.scheme in ("http", "https") and parts.netloc.lower() == host.lower()


class LoginLimiter:
    """At most MAX_FAILURES failed logins in FAILURE_WINDOW_S; the clock is passed in (seconds)."""

    def __init__(self, clock: Callable[[], float]):
        self.clock = clock
        self._failures: deque[float] = deque()

    def _trim(self) -> None:
        now = self.clock()
        while self._failures and self._failures[0] < now - FAILURE_WINDOW_S:
            self._failures.popleft()

    def blocked(self) -> bool:
        self._trim()
        return len(self._failures) >= MAX_FAILURES

    def failed(self) -> None:
        self._failures.append(self.clock())
        self._trim()
