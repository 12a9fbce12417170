"""The only module that talks to the broker (paho-mqtt 2.x, MQTT v5).

It owns: the stable client id, the retained online status and the offline last will, reconnect with
backoff, re-subscription on every reconnect, envelope creation and sequence numbers, validation of
everything received (rejected input becomes an fgc.error event) and of everything published.
Handlers run on paho's network thread, one message at a time; a QoS 1 message is acknowledged only
after its handler returns, so a crash mid-handler means redelivery, not loss.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import paho.mqtt.client as mqtt
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties

from . import __version__, credentials, registry
from .clock import rfc3339_ms
from .config import BrokerSettings, ConfigError
from .envelope import Sequencer, make_envelope, source_for
from .registry import ErrorCode, EventType
from .schemas import MAX_PAYLOAD_BYTES, InvalidMessage, SchemaStore, store

log = logging.getLogger("fgc.bus")

ERROR_INPUT_CHARS = 1000
SESSION_TAKEN_OVER = 142  # MQTT v5 DISCONNECT reason code


@dataclass
class Event:
    """A validated message as a handler sees it."""

    topic: str
    envelope: dict[str, Any]
    retained: bool
    payload: bytes

    @property
    def type(self) -> str:
        return self.envelope["type"]

    @property
    def data(self) -> dict[str, Any]:
        return self.envelope["data"]

    @property
    def id(self) -> str:
        return self.envelope["id"]


RawMessage = mqtt.MQTTMessage  # what a raw handler receives: .topic, .payload, .retain, .qos, .mid
Handler = Callable[[Event], None]
RawHandler = Callable[[RawMessage], None]


def topic_matches(topic_filter: str, topic: str) -> bool:
    """MQTT wildcard matching, so that no service needs paho for it."""
    return mqtt.topic_matches_sub(topic_filter, topic)


@dataclass
class _Subscription:
    filter: str  # what is sent to the broker (may be $share/<group>/...)
    match: str  # what a received topic is matched against
    qos: int
    handler: Handler | None = None
    raw_handler: RawHandler | None = None
    accept: frozenset[str] | None = None


@dataclass
class BusOptions:
    persistent: bool = False  # clean start off + session expiry: the broker queues while we are down
    session_expiry_s: int = 7 * 24 * 3600
    client_id: str | None = None  # default fgc-<rig>-<service>
    max_inflight: int = 100
    manual_ack: bool = False  # raw handlers ack QoS 1 messages themselves (Bus.ack) once durable (recorder)
    announce: bool = True  # retained online status + offline will; off for short-lived tools (the CLI)
    status_extra: dict[str, Any] = field(default_factory=dict)


class Bus:
    def __init__(
        self,
        broker: BrokerSettings,
        rig: str,
        service: str,
        *,
        config_digest: str = "",
        options: BusOptions | None = None,
        schemas: SchemaStore | None = None,
        version: str = __version__,
    ):
        self.broker = broker
        self.rig = rig
        self.service = service
        self.source = source_for(rig, service)
        self.options = options or BusOptions()
        self.schemas = schemas or store()
        self.version = version
        self.config_digest = config_digest
        self.client_id = self.options.client_id or f"fgc-{rig}-{service}"
        self.connected = threading.Event()
        self._sequence = Sequencer()
        self._subs: list[_Subscription] = []
        self._lock = threading.Lock()
        self._started_at = rfc3339_ms()
        self._stopping = False
        self._client: mqtt.Client | None = None
        self.on_connect_hooks: list[Callable[[], None]] = []
        self.identity: credentials.Identity | None = None  # resolved in start()

    # ---- topics -------------------------------------------------------------------------------
    def topic(self, event_type: str, **params: str) -> str:
        k = registry.kind(event_type)
        if "service" in k.params:
            params.setdefault("service", self.service)
        return k.topic_for(self.rig, **params)

    def filter(self, event_type: str, **params: str) -> str:
        return registry.kind(event_type).filter_for(self.rig, **params)

    # ---- life -------------------------------------------------------------------------------
    def start(self, wait_s: float | None = None) -> None:
        """Connect in the background; reconnects forever. Optionally wait for the first connection."""
        client = mqtt.Client(
            mqtt.CallbackAPIVersion.VERSION2,
            client_id=self.client_id,
            protocol=mqtt.MQTTv5,
            reconnect_on_failure=True,
            manual_ack=self.options.manual_ack,
        )
        client.enable_logger(logging.getLogger("paho"))
        client.reconnect_delay_set(min_delay=1, max_delay=15)
        client.max_inflight_messages_set(self.options.max_inflight)
        self._authenticate(client)
        if self.options.announce:
            client.will_set(
                self.topic(EventType.SERVICE_STATUS),
                self._status_payload("offline", "connection lost", 0),
                qos=1,
                retain=True,
            )
        client.on_connect = self._on_connect
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        client.on_publish = self._on_publish
        self._client = client
        props = Properties(PacketTypes.CONNECT)
        if self.options.persistent:
            props.SessionExpiryInterval = self.options.session_expiry_s
        clean_start = not self.options.persistent
        client.connect_async(
            self.broker.host,
            self.broker.port,
            keepalive=self.broker.keepalive_s,
            clean_start=clean_start,
            properties=props,
        )
        client.loop_start()
        if wait_s is not None and not self.connected.wait(wait_s):
            log.warning(
                "broker %s:%s not reachable yet; retrying in the background", self.broker.host, self.broker.port
            )

    def _authenticate(self, client: mqtt.Client) -> None:
        """Username and password from the [broker] contract (fgc_common.credentials); TLS when tls_ca is set."""
        ident = credentials.resolve(self.broker, self.service)
        self.identity = ident
        client.username_pw_set(ident.username, ident.password)
        if ident.password is None:
            log.warning("no password for broker user %s: %s", ident.username, ident.source)
        b = self.broker
        if b.tls_ca:
            try:
                client.tls_set(ca_certs=b.tls_ca, certfile=b.tls_cert or None, keyfile=b.tls_key or None)
            except (OSError, ValueError) as exc:  # ssl.SSLError is an OSError
                raise ConfigError(f"[broker] TLS files (tls_ca {b.tls_ca!r}, tls_cert {b.tls_cert!r}): {exc}") from None
        tls = f", TLS with CA {b.tls_ca}" if b.tls_ca else ""
        log.info("broker user %s (password from %s)%s", ident.username, ident.source, tls)

    def stop(self, reason: str = "shutdown") -> None:
        """Publish offline (retained), disconnect, stop the network loop."""
        self._stopping = True
        client = self._client
        if client is None:
            return
        if self.connected.is_set() and self.options.announce:
            info = client.publish(
                self.topic(EventType.SERVICE_STATUS),
                self._status_payload("offline", reason, self._sequence.next()),
                qos=1,
                retain=True,
            )
            try:
                info.wait_for_publish(2.0)
            except (RuntimeError, ValueError):
                pass
        # network thread first, then DISCONNECT (written at once without a thread): the other order
        # races paho's loop against the closing socket and logs a spurious ERROR on an orderly stop
        client.loop_stop()
        client.disconnect()
        self._client = None
        self.connected.clear()

    def _status_payload(self, state: str, reason: str | None, sequence: int) -> bytes:
        data: dict[str, Any] = {
            "service": self.service,
            "state": state,
            "version": self.version,
            "config_digest": self.config_digest,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started_at": self._started_at,
        }
        if reason:
            data["reason"] = reason
        data.update(self.options.status_extra)
        env = make_envelope(self.source, EventType.SERVICE_STATUS, data, sequence)
        self.schemas.validate_event(env)
        return json.dumps(env).encode()

    def _on_connect(self, client, userdata, flags, reason_code, properties) -> None:
        if reason_code.is_failure:
            ident = self.identity
            log.error(
                "broker refused the connection as user %s (password from %s): %s",
                ident.username if ident else "?",
                ident.source if ident else "?",
                reason_code,
            )
            # read the password again before the next attempt: `make credentials` may have run since, or
            # the password was rotated
            try:
                self.identity = credentials.resolve(self.broker, self.service)
                client.username_pw_set(self.identity.username, self.identity.password)
            except ConfigError as exc:
                log.error("%s", exc)
            return
        log.info(
            "connected to %s:%s as user %s (session present: %s)",  # the broker makes the user the client id
            self.broker.host,
            self.broker.port,
            self.identity.username if self.identity else self.client_id,
            flags.session_present,
        )
        _no_delay(client)
        with self._lock:
            subs = list(self._subs)
        for sub in subs:
            client.subscribe(sub.filter, qos=sub.qos)
        if self.options.announce:
            client.publish(
                self.topic(EventType.SERVICE_STATUS),
                self._status_payload("online", None, self._sequence.next()),
                qos=1,
                retain=True,
            )
        self.connected.set()
        for hook in self.on_connect_hooks:
            try:
                hook()
            except Exception:  # a hook must not take the network thread down
                log.exception("on-connect hook failed")

    def _on_disconnect(self, client, userdata, flags, reason_code, properties) -> None:
        self.connected.clear()
        if self._stopping:
            return
        if reason_code == SESSION_TAKEN_OVER:
            # the broker binds the client id to the user: another process connected with our identity
            log.error(
                "another client connected as broker user %s and took this session over: is a second %s running?",
                self.identity.username if self.identity else "?",
                self.service,
            )
        else:
            log.warning("disconnected from broker (%s); reconnecting", reason_code)

    def _on_publish(self, client, userdata, mid, reason_code, properties) -> None:
        if reason_code.is_failure:  # QoS 1 only: the broker drops a refused QoS 0 publish silently
            user = self.identity.username if self.identity else "?"
            log.error("broker refused publish mid %s from user %s: %s (see the ACL)", mid, user, reason_code)

    # ---- subscribe ----------------------------------------------------------------------------
    def subscribe(
        self,
        topic_filter: str,
        handler: Handler,
        *,
        accept: set[str] | frozenset[str] | None = None,
        qos: int = 1,
        share_group: str | None = None,
    ) -> None:
        """Deliver validated events on topic_filter to handler; everything invalid becomes fgc.error."""
        self._add(
            _Subscription(
                self._shared(topic_filter, share_group),
                topic_filter,
                qos,
                handler=handler,
                accept=frozenset(map(str, accept)) if accept is not None else None,
            )
        )

    def subscribe_raw(self, topic_filter: str, handler: RawHandler, *, qos: int = 1) -> None:
        """Deliver every message unvalidated (the recorder stores what it was given)."""
        self._add(_Subscription(topic_filter, topic_filter, qos, raw_handler=handler))

    def subscribe_event(
        self, event_type: str, handler: Handler, *, share_group: str | None = None, **params: str
    ) -> None:
        k = registry.kind(event_type)
        self.subscribe(
            k.filter_for(self.rig, **params), handler, accept={event_type}, qos=k.qos, share_group=share_group
        )

    @staticmethod
    def _shared(topic_filter: str, group: str | None) -> str:
        return f"$share/{group}/{topic_filter}" if group else topic_filter

    def _add(self, sub: _Subscription) -> None:
        with self._lock:
            self._subs.append(sub)
        if self._client is not None and self.connected.is_set():
            self._client.subscribe(sub.filter, qos=sub.qos)

    def _on_message(self, client, userdata, msg: mqtt.MQTTMessage) -> None:
        with self._lock:
            subs = [s for s in self._subs if mqtt.topic_matches_sub(s.match, msg.topic)]
        for sub in subs:
            try:
                if sub.raw_handler is not None:
                    sub.raw_handler(msg)
                else:
                    self._deliver(sub, msg)
            except Exception as exc:  # never let a handler kill the network thread
                log.exception("handler for %s failed", msg.topic)
                self.error(
                    ErrorCode.HANDLER_EXCEPTION, f"{type(exc).__name__}: {exc}", topic=msg.topic, input=msg.payload
                )
        if self.options.manual_ack and not any(s.raw_handler is not None for s in subs):
            self.ack(msg)  # validated handlers keep the automatic ack-after-return semantics

    def ack(self, msg: mqtt.MQTTMessage) -> None:
        """With BusOptions(manual_ack=True): acknowledge a message a raw handler took, once it is durable.

        Acks must be sent in the order the messages arrived (MQTT requires it for QoS 1).
        """
        client = self._client
        # not connected: the ack could not be sent anyway; the broker redelivers the message to the
        # persistent session on reconnect and the caller drops the duplicate
        if client is not None and msg.qos > 0 and self.connected.is_set():
            client.ack(msg.mid, msg.qos)

    def _deliver(self, sub: _Subscription, msg: mqtt.MQTTMessage) -> None:
        try:
            env = self.schemas.parse(msg.payload, MAX_PAYLOAD_BYTES)
            if sub.accept is not None and env["type"] not in sub.accept:
                raise InvalidMessage(
                    ErrorCode.INPUT_UNEXPECTED_TYPE,
                    f"type {env['type']!r} not accepted on {sub.match} (expected {sorted(sub.accept)})",
                )
        except InvalidMessage as exc:
            if msg.topic == self.topic("fgc.error.v1"):
                log.warning("ignoring invalid message on the error topic: %s", exc)
                return
            log.warning("rejected message on %s: %s", msg.topic, exc)
            self.error(exc.code, str(exc), topic=msg.topic, input=msg.payload)
            return
        assert sub.handler is not None
        sub.handler(Event(msg.topic, env, bool(msg.retain), msg.payload))

    # ---- publish ------------------------------------------------------------------------------
    def publish(
        self,
        event_type: str,
        data: dict[str, Any],
        *,
        wait_s: float | None = None,
        retain: bool | None = None,
        **params: str,
    ) -> mqtt.MQTTMessageInfo:
        """Wrap data in an envelope, validate it, publish with the registry's QoS and retain flag.

        With wait_s, block until the broker acknowledged (QoS 1) or the time ran out; check
        `info.is_published()` before dropping a durable copy.
        """
        k = registry.kind(event_type)
        env = make_envelope(self.source, k.type, data, self._sequence.next())
        self.schemas.validate_event(env)  # an invalid outgoing event is a bug: fail loudly
        return self.publish_envelope(
            self.topic(event_type, **params),
            env,
            qos=k.qos,
            retain=k.retain if retain is None else retain,
            wait_s=wait_s,
        )

    def publish_envelope(
        self, topic: str, env: dict[str, Any], *, qos: int = 1, retain: bool = False, wait_s: float | None = None
    ) -> mqtt.MQTTMessageInfo:
        return self.publish_raw(
            topic, json.dumps(env, separators=(",", ":")).encode(), qos=qos, retain=retain, wait_s=wait_s
        )

    def publish_raw(
        self, topic: str, payload: bytes, *, qos: int = 1, retain: bool = False, wait_s: float | None = None
    ) -> mqtt.MQTTMessageInfo:
        if self._client is None:
            raise RuntimeError("bus not started")
        info = self._client.publish(topic, payload, qos=qos, retain=retain)
        if wait_s is not None:
            try:
                info.wait_for_publish(wait_s)
            except (RuntimeError, ValueError) as exc:
                log.warning("publish to %s not queued: %s", topic, exc)
        return info

    def error(
        self, code: str, message: str, *, topic: str | None = None, input: bytes | str | None = None, **extra: Any
    ) -> None:
        """Publish an fgc.error event; the offending input is truncated."""
        data: dict[str, Any] = {"service": self.service, "code": code, "message": message[:2000]}
        if topic is not None:
            data["topic"] = topic[:1000]
        if input is not None:
            raw = input if isinstance(input, bytes) else input.encode("utf-8", "replace")
            data["input_bytes"] = len(raw)
            data["input"] = raw[:ERROR_INPUT_CHARS].decode("utf-8", "replace")[:ERROR_INPUT_CHARS]
        data.update({k: v for k, v in extra.items() if v is not None})
        try:
            self.publish("fgc.error.v1", data)
        except Exception:
            log.exception("could not publish error event %s", code)


def _no_delay(client: mqtt.Client) -> None:
    """TCP_NODELAY: with Nagle on, a small event sent while earlier telemetry is still unacknowledged
    waits for the peer's delayed ACK, ~40 ms on Linux (measured: motor cmd -> accepted 43 ms -> 4 ms,
    with the broker's set_tcp_nodelay too)."""
    sock = client.socket()
    try:
        if sock is not None and sock.family in (socket.AF_INET, socket.AF_INET6):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except (OSError, AttributeError):
        pass
