"""Operator login: the password file, signed session cookies, the CSRF checks and failed-login limits.

Security model (docs/dashboard.md): the cookie is signed (itsdangerous, key derived from the password,
so changing the password ends every session), HttpOnly, SameSite=Strict and, over TLS, Secure; the
server keeps the sessions it issued, so a logout (or a restart) ends one for good; every state-changing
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
import threading
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from itsdangerous import BadSignature, URLSafeTimedSerializer

log = logging.getLogger("fgc.dashboard.auth")

COOKIE = "fgc_session"
CSRF_HEADER = "x-csrf-token"
MAX_FAILURES = 10  # failed logins (form or Bearer) of one client within FAILURE_WINDOW_S before it is refused
FAILURE_WINDOW_S = 60.0
MAX_CLIENTS = 4096  # clients whose failures are remembered (the oldest forgotten first)
MAX_SESSIONS = 1024  # live sessions; beyond, the oldest ends
PASSWORD_BYTES = 32  # a generated password: 256 random bits, 43 characters


def load_or_create_password(path: str | os.PathLike) -> str:
    """The login password from its file; on first start a new random one, written with mode 0600. Only
    the file's path is logged: a log is shipped, kept and read by more people than the rig's root."""
    p = Path(path)
    if p.is_file():
        text = p.read_text(encoding="utf-8").strip()
        if len(text) < 8:
            raise ValueError(f"{p}: the dashboard login password must have at least 8 characters")
        return text
    p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    password = secrets.token_urlsafe(PASSWORD_BYTES)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(password + "\n")
    log.warning("generated the dashboard operator login password: read it in %s (mode 0600)", p)
    return password


@dataclass(frozen=True)
class Session:
    user: str
    csrf: str


class Sessions:
    """Signed cookies of the sessions this process issued and has not ended (a signature alone would
    keep a stolen or logged-out cookie valid until it expires)."""

    def __init__(self, password: str, max_age_s: int):
        self._password = password
        self.max_age_s = max_age_s
        key = hashlib.sha256(b"fgc-dashboard-session\0" + password.encode()).hexdigest()
        self._signer = URLSafeTimedSerializer(key, salt="fgc-session")
        self._live: OrderedDict[str, None] = OrderedDict()  # CSRF token (unique a session) -> live
        self._lock = threading.Lock()

    def check_password(self, given: str) -> bool:
        return hmac.compare_digest(given.encode(), self._password.encode())

    def issue(self, user: str = "operator") -> tuple[str, Session]:
        s = Session(user, secrets.token_urlsafe(24))
        with self._lock:
            self._live[s.csrf] = None
            while len(self._live) > MAX_SESSIONS:
                self._live.popitem(last=False)
        return self._signer.dumps({"u": s.user, "c": s.csrf}), s

    def end(self, session: Session) -> None:
        with self._lock:
            self._live.pop(session.csrf, None)

    def read(self, cookie: str | None) -> Session | None:
        if not cookie:
            return None
        try:
            d = self._signer.loads(cookie, max_age=self.max_age_s)
        except BadSignature:  # also SignatureExpired
            return None
        if not isinstance(d, dict) or not isinstance(d.get("u"), str) or not isinstance(d.get("c"), str):
            return None
        with self._lock:
            if d["c"] not in self._live:
                return None  # logged out, or issued before a restart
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
    """At most MAX_FAILURES failed logins a client (source address) in FAILURE_WINDOW_S, counting the
    login form and wrong Bearer tokens alike. Per client, so nobody locks the operator out by failing
    on purpose from another machine; the clock is passed in (seconds)."""

    def __init__(self, clock: Callable[[], float]):
        self.clock = clock
        self._failures: OrderedDict[str, deque[float]] = OrderedDict()
        self._lock = threading.Lock()

    def _recent(self, client: str) -> deque[float] | None:
        q = self._failures.get(client)
        if q is None:
            return None
        now = self.clock()
        while q and q[0] < now - FAILURE_WINDOW_S:
            q.popleft()
        if not q:
            del self._failures[client]
            return None
        return q

    def blocked(self, client: str) -> bool:
        with self._lock:
            q = self._recent(client)
            return q is not None and len(q) >= MAX_FAILURES

    def failed(self, client: str) -> None:
        with self._lock:
            q = self._recent(client)
            if q is None:
                q = self._failures[client] = deque(maxlen=MAX_FAILURES)
            q.append(self.clock())
            self._failures.move_to_end(client)
            while len(self._failures) > MAX_CLIENTS:
                self._failures.popitem(last=False)
