"""Helpers of the security tests: log in as a user, build envelopes, TLS arguments (the raw client is the
probe module's RawClient: who logged in, what the broker answered, what arrived)."""

from __future__ import annotations

import json
import ssl

from fgc_common.envelope import make_envelope
from tests.harness.bus_probe import RawClient as Client

NOT_AUTHORIZED = 135  # MQTT v5 reason code (CONNACK, PUBACK)


def login(broker, user: str, **kw) -> Client:
    """A connected client of `broker` as `user` (its password from the test credentials)."""
    return Client(broker.host, broker.port, user, broker.password(user), **kw).connect()


def envelope_bytes(source: str, event_type: str, data: dict, seq: int = 1) -> bytes:
    return json.dumps(make_envelope(source, event_type, data, seq)).encode()


def tls_args(ca: str | None, cert: str | None = None, key: str | None = None) -> dict:
    return {"ca_certs": ca, "certfile": cert, "keyfile": key, "cert_reqs": ssl.CERT_REQUIRED}
