"""Who may do what at the site: reading (open on loopback by default), and steering per rig.

The rig dashboard's pieces are used as they are (dashboard.auth: signed sessions, the Origin and
double-submit CSRF checks, the failed-login limit; dashboard.access.LoginRequired); what differs is
that the site has many accounts, each with its own password file and its own list of rigs.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass

from fastapi import HTTPException, Request

from dashboard.access import LoginRequired, client_of
from dashboard.auth import COOKIE, CSRF_HEADER, Session, same_origin

from .config import OperatorAccount


@dataclass(frozen=True)
class Caller:
    session: Session | None
    account: OperatorAccount | None

    @property
    def user(self) -> str:
        return self.account.name if self.account else "anonymous"

    def may_steer(self, rig: str) -> bool:
        return self.account is not None and self.account.may_steer(rig)


def _dash(request: Request):
    return request.app.state.dash


def caller_of(request: Request) -> Caller:
    dash = _dash(request)
    session = dash.sessions.read(request.cookies.get(COOKIE))
    account = dash.settings.account(session.user) if session is not None else None
    if session is not None and account is None:
        session = None  # an account removed from the config since: its cookie is void
    auth = request.headers.get("authorization", "")
    if account is None and auth.lower().startswith("bearer "):
        # a Bearer token counts like a login attempt: a wrong one is a failure of this client, and a client
        # over its limit gets 429 whatever it sends (as on the rig dashboard)
        client = client_of(request)
        if dash.limiter.blocked(client):
            raise HTTPException(429, "too many failed logins from this address; try again in a minute")
        name, _, token = auth[7:].strip().partition(":")  # Bearer <account>:<password>
        acc = dash.settings.account(name)
        if acc is not None and check_password(dash.passwords.get(acc.name, ""), token):
            return Caller(None, acc)
        dash.limiter.failed(client)
    return Caller(session, account)


def check_password(want: str, given: str) -> bool:
    return bool(want) and hmac.compare_digest(want.encode(), given.encode())


def api_reader(request: Request) -> Caller:
    c = caller_of(request)
    if c.account is None and not _dash(request).reads_open:
        raise HTTPException(401, "login required: POST /api/login, or send Authorization: Bearer <account>:<password>")
    return c


def page_reader(request: Request) -> Caller:
    c = caller_of(request)
    if c.account is None and not _dash(request).reads_open:
        raise LoginRequired()
    return c


def operator(request: Request) -> Caller:
    """A logged-in account whose request passes the Origin and CSRF checks (or a bearer token);
    which rigs it may steer is checked per rig by the control route."""
    c = caller_of(request)
    if c.account is not None and c.session is None:
        return c  # bearer: a browser never adds this header by itself
    if c.session is None or c.account is None:
        raise HTTPException(401, "login required to steer a rig")
    if not same_origin(request.headers.get("origin"), request.headers.get("referer"), request.headers.get("host")):
        raise HTTPException(403, "cross-origin request refused (Origin/Referer does not match Host)")
    if request.headers.get(CSRF_HEADER) != c.session.csrf:
        raise HTTPException(403, "missing or wrong X-CSRF-Token")
    return c
