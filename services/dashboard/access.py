"""Who may do what: FastAPI dependencies for reading (open on loopback by default) and for controls
(a logged-in operator whose request passes the Origin and CSRF-token checks, or a bearer token)."""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import HTTPException, Request

from .auth import COOKIE, CSRF_HEADER, Session, same_origin


class LoginRequired(Exception):
    """A page that needs a login was asked for without one: the login page is shown instead."""


@dataclass(frozen=True)
class Caller:
    session: Session | None
    bearer: bool

    @property
    def user(self) -> str:
        if self.session is not None:
            return self.session.user
        return "token" if self.bearer else "anonymous"

    @property
    def operator(self) -> bool:
        return self.session is not None or self.bearer


def client_of(request: Request) -> str:
    """The failed-login limits' key: the peer's address (the dashboard serves directly, no proxy)."""
    return request.client.host if request.client else "?"


def caller_of(request: Request) -> Caller:
    """Who sent the request. A Bearer token counts like a login attempt: a wrong one is a failure of
    this client, and a client over its failure limit gets 429 whatever it sends."""
    dash = request.app.state.dash
    session = dash.sessions.read(request.cookies.get(COOKIE))
    auth = request.headers.get("authorization", "")
    bearer = False
    if auth.lower().startswith("bearer "):
        client = client_of(request)
        if dash.limiter.blocked(client):
            raise HTTPException(429, "too many failed logins from this address; try again in a minute")
        bearer = dash.sessions.check_password(auth[7:].strip())
        if not bearer:
            dash.limiter.failed(client)
    return Caller(session, bearer)


def api_reader(request: Request) -> Caller:
    """Dependency of every read-only API route."""
    c = caller_of(request)
    if not (c.operator or request.app.state.dash.reads_open):
        raise HTTPException(401, "login required: POST /api/login, or send Authorization: Bearer <password>")
    return c


def page_reader(request: Request) -> Caller:
    """Dependency of every HTML page except the login page."""
    c = caller_of(request)
    if not (c.operator or request.app.state.dash.reads_open):
        raise LoginRequired()
    return c


def operator(request: Request) -> Caller:
    """Dependency of every control: 401 without a login, 403 when the request may be forged."""
    c = caller_of(request)
    if c.bearer:
        return c  # a browser never sends this header by itself: no cross-site forgery possible
    if c.session is None:
        raise HTTPException(401, "login required to steer the rig")
    if not same_origin(request.headers.get("origin"), request.headers.get("referer"), request.headers.get("host")):
        raise HTTPException(403, "cross-origin request refused (Origin/Referer does not match Host)")
    if request.headers.get(CSRF_HEADER) != c.session.csrf:
        raise HTTPException(403, "missing or wrong X-CSRF-Token")
    return c
