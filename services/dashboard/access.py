"""Who may do what: FastAPI dependencies for reading (open on loopback by default) and for controls
(a logged-in operator whose request passes the Origin and CSRF-token checks, or a bearer token); and
the login's own steps, which the site dashboard's accounts share: the gate before a password is
checked, the session cookie set and ended."""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import HTTPException, Request, Response

from .auth import COOKIE, CSRF_HEADER, LoginLimiter, Session, Sessions, same_origin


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


def login_client(request: Request, limiter: LoginLimiter) -> str:
    """The client a login comes from, once it may try: a cross-origin login is refused (403), a client
    over its failure limit waits (429). Its failures are its own: one client never locks another out."""
    origin = request.headers.get("origin")
    if origin and not same_origin(origin, None, request.headers.get("host")):
        raise HTTPException(403, "cross-origin login refused")
    client = client_of(request)
    if limiter.blocked(client):
        raise HTTPException(429, "too many failed logins from this address; try again in a minute")
    return client


def set_session_cookie(response: Response, cookie: str, max_age_s: int, tls: bool) -> None:
    # HttpOnly, SameSite=Strict; over TLS Secure: the cookie never goes out in clear
    response.set_cookie(COOKIE, cookie, max_age=max_age_s, httponly=True, samesite="strict", secure=tls, path="/")


def end_session(request: Request, response: Response, sessions: Sessions, tls: bool) -> None:
    """End this browser's session on the server (the cookie, kept or copied, no longer logs in); drop it."""
    session = sessions.read(request.cookies.get(COOKIE))
    if session is not None:
        sessions.end(session)
    response.delete_cookie(COOKIE, path="/", secure=tls, httponly=True, samesite="strict")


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
