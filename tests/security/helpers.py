"""Raw MQTT clients for the security tests: who logged in, what the broker answered, what arrived."""

from __future__ import annotations

import json
import ssl
import threading
import time
from dataclasses import dataclass, field

import paho.mqtt.client as mqtt
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties

from fgc_common.envelope import make_envelope

NOT_AUTHORIZED = 135  # MQTT v5 reason code (CONNACK, PUBACK)


@dataclass
class Client:
    """A paho client that records its CONNACK, its PUBACK reason codes and every message it receives."""

    host: str
    port: int
    username: str | None = None
    password: str | None = None
    client_id: str = ""
    clean_start: bool = True
    session_expiry_s: int = 0
    tls: dict | None = None  # paho tls_set() arguments
    connack: mqtt.ReasonCode | None = None
    session_present: bool | None = None
    pubacks: dict[int, int] = field(default_factory=dict)
    messages: list[mqtt.MQTTMessage] = field(default_factory=list)
    disconnects: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._cond = threading.Condition()
        self.c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=self.client_id, protocol=mqtt.MQTTv5)
        if self.username is not None:
            self.c.username_pw_set(self.username, self.password)
        if self.tls is not None:
            self.c.tls_set(**self.tls)
        self.c.on_connect = self._on_connect
        self.c.on_publish = self._on_publish
        self.c.on_message = self._on_message
        self.c.on_disconnect = self._on_disconnect

    def _on_connect(self, c, u, flags, rc, props) -> None:
        with self._cond:
            self.connack, self.session_present = rc, flags.session_present
            self._cond.notify_all()

    def _on_publish(self, c, u, mid, rc, props) -> None:
        with self._cond:
            self.pubacks[mid] = rc.value
            self._cond.notify_all()

    def _on_message(self, c, u, msg) -> None:
        with self._cond:
            self.messages.append(msg)
            self._cond.notify_all()

    def _on_disconnect(self, c, u, flags, rc, props) -> None:
        with self._cond:
            self.disconnects.append(rc.value)
            self._cond.notify_all()

    def connect(self, timeout: float = 10.0) -> Client:
        """Connect and wait for the CONNACK (or the connection's end); never reconnects on its own."""
        props = Properties(PacketTypes.CONNECT)
        if self.session_expiry_s:
            props.SessionExpiryInterval = self.session_expiry_s
        self.c.reconnect_delay_set(60, 60)  # a refused client must not retry behind the test's back
        self.c.connect(self.host, self.port, keepalive=30, clean_start=self.clean_start, properties=props)
        self.c.loop_start()
        self.wait(lambda: self.connack is not None or self.disconnects, timeout, "a CONNACK")
        return self

    @property
    def accepted(self) -> bool:
        return self.connack is not None and not self.connack.is_failure

    def wait(self, predicate, timeout: float = 10.0, what: str = "condition"):
        deadline = time.monotonic() + timeout
        with self._cond:
            while not (value := predicate()):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout}s waiting for {what}")
                self._cond.wait(min(left, 0.2))
            return value

    def subscribe(self, topic: str, qos: int = 1) -> None:
        done = threading.Event()
        self.c.on_subscribe = lambda *a: done.set()
        self.c.subscribe(topic, qos=qos)
        assert done.wait(10), f"no SUBACK for {topic}"

    def publish(self, topic: str, payload: bytes, qos: int = 1, retain: bool = False) -> int:
        """Publish and, for QoS 1, wait for the PUBACK; returns its reason code (0 for QoS 0)."""
        info = self.c.publish(topic, payload, qos=qos, retain=retain)
        if qos == 0:
            info.wait_for_publish(10)
            return 0
        self.wait(lambda: info.mid in self.pubacks, 10, "a PUBACK")
        return self.pubacks[info.mid]

    def topics(self) -> list[str]:
        with self._cond:
            return [m.topic for m in self.messages]

    def close(self) -> None:
        self.c.disconnect()
        self.c.loop_stop()


def login(broker, user: str, **kw) -> Client:
    """A connected client of `broker` as `user` (its password from the test credentials)."""
    return Client(broker.host, broker.port, user, broker.password(user), **kw).connect()


def envelope_bytes(source: str, event_type: str, data: dict, seq: int = 1) -> bytes:
    return json.dumps(make_envelope(source, event_type, data, seq)).encode()


def tls_args(ca: str | None, cert: str | None = None, key: str | None = None) -> dict:
    return {"ca_certs": ca, "certfile": cert, "keyfile": key, "cert_reqs": ssl.CERT_REQUIRED}
