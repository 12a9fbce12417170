"""The only module that talks to the broker (paho-mqtt 2.x, MQTT v5): the transport under BusBase.

It owns: the stable client id, the retained online status and the offline last will, reconnect with
backoff, re-subscription on every reconnect. Envelopes, sequence numbers, validation of everything
received (rejected input becomes an fgc.error event) and of everything published live in
`bus_base.BusBase`, shared with the in-memory test double `fgc_testing.fakebus.FakeBus`.
Handlers run on paho's network thread, one message at a time; a QoS 1 message is acknowledged only
after its handler returns, so a crash mid-handler means redelivery, not loss.
"""

from __future__ import annotations

import logging
import socket
import ssl
from typing import Any

import paho.mqtt._packet as paho_packet
import paho.mqtt.client as mqtt
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties

from . import __version__, credentials
from .bus_base import (
    STATUS,
    BusBase,
    BusOptions,
    Event,
    Handler,
    InvalidHandler,
    PublishInfo,
    RawHandler,
    RawMessage,
    Rejection,
    Subscription,
    acknowledged,
    topic_matches,
)
from .config import BrokerSettings, ConfigError
from .registry import EventType
from .schemas import SchemaStore

__all__ = [
    "Bus",
    "BusOptions",
    "Event",
    "Handler",
    "InvalidHandler",
    "PublishInfo",
    "RawHandler",
    "RawMessage",
    "Rejection",
    "acknowledged",
    "tls_context",
    "topic_matches",
]

log = logging.getLogger("fgc.common.bus")

SESSION_TAKEN_OVER = 142  # MQTT v5 DISCONNECT reason code


class _ClosingSSLSocket(ssl.SSLSocket):
    """A TLS socket that closes itself when its handshake fails. paho 2.2 drops the socket of a refused
    handshake unclosed (its _ssl_wrap_socket has no clean-up): every refused connection attempt left
    one to the garbage collector, with a ResourceWarning."""

    def do_handshake(self, block: bool = False) -> None:
        try:
            super().do_handshake(block)
        except (ssl.SSLWantReadError, ssl.SSLWantWriteError):
            raise  # a non-blocking handshake still under way
        except BaseException:
            self.close()
            raise


def tls_context(
    ca_certs: str | None,
    certfile: str | None = None,
    keyfile: str | None = None,
    cert_reqs: ssl.VerifyMode = ssl.CERT_REQUIRED,
) -> ssl.SSLContext:
    """The client context paho's tls_set() would build (the CA file, or the system's CAs for None; the
    host name checked unless cert_reqs is CERT_NONE), whose sockets close on a failed handshake."""
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    if certfile is not None:
        context.load_cert_chain(certfile, keyfile)
    if cert_reqs == ssl.CERT_NONE:
        context.check_hostname = False
    context.verify_mode = cert_reqs
    if ca_certs is not None:
        context.load_verify_locations(ca_certs)
    else:
        context.load_default_certs()
    context.sslsocket_class = _ClosingSSLSocket
    return context


class LeanProperties(Properties):
    """paho's Properties, built without rebuilding its tables and unpacked without clearing them when empty.

    paho makes one for every PUBLISH it receives (MQTT v5): its __init__ rebuilds three constant tables
    and unpack() first probes 27 attribute names, ~27 µs a message together, about a quarter of the
    recorder's whole per-message cost and a share of every telemetry hop's. The tables here are the
    same objects for every instance (paho only reads them); everything else is paho's own code.
    tests/fgc_common/test_bus_properties.py holds it to paho's results and checks that it is in use.
    """

    _TABLES = Properties(PacketTypes.PUBLISH)

    def __init__(self, packetType: int):  # paho's parameter name
        self.packetType = packetType
        self.types = self._TABLES.types
        self.names = self._TABLES.names
        self.properties = self._TABLES.properties

    def unpack(self, buffer: bytes | bytearray) -> tuple[Properties, int]:
        if buffer[:1] == b"\x00" and len(self.__dict__) == 4:  # no properties, none set: nothing to clear
            return self, 1
        result: tuple[Properties, int] = super().unpack(buffer)  # type: ignore[no-untyped-call]
        return result


if getattr(paho_packet, "Properties", None) is Properties:  # where decode_publish finds it (paho 2.1, 2.2)
    paho_packet.Properties = LeanProperties  # type: ignore[misc]


class Bus(BusBase):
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
        super().__init__(rig, service, config_digest=config_digest, options=options, schemas=schemas, version=version)
        self.broker = broker
        self._client: mqtt.Client | None = None
        self.identity: credentials.Identity | None = None  # resolved in start()
        self.refused = 0  # QoS 1 publishes the broker acknowledged with a failure (its ACL denied them)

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
        # bounded: beyond it publish() returns MQTT_ERR_QUEUE_SIZE at once (counted in queue_full)
        client.max_queued_messages_set(self.options.max_queued)
        self._authenticate(client)
        if self.options.announce:
            client.will_set(
                self.topic(EventType.SERVICE_STATUS),
                self._status_payload("offline", "connection lost", 0),
                qos=STATUS.qos,
                retain=STATUS.retain,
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
                client.tls_set_context(tls_context(b.tls_ca, b.tls_cert or None, b.tls_key or None))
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
                qos=STATUS.qos,
                retain=STATUS.retain,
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

    def _on_connect(
        self,
        client: mqtt.Client,
        userdata: Any,
        flags: mqtt.ConnectFlags,
        reason_code: mqtt.ReasonCode,
        properties: Properties | None,
    ) -> None:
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
        self._connected()

    def _on_disconnect(
        self,
        client: mqtt.Client,
        userdata: Any,
        flags: mqtt.DisconnectFlags,
        reason_code: mqtt.ReasonCode,
        properties: Properties | None,
    ) -> None:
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

    def _on_publish(
        self, client: mqtt.Client, userdata: Any, mid: int, reason_code: mqtt.ReasonCode, properties: Properties | None
    ) -> None:
        if reason_code.is_failure:  # QoS 1 only: the broker drops a refused QoS 0 publish silently
            self.refused += 1
            user = self.identity.username if self.identity else "?"
            log.error("broker refused publish mid %s from user %s: %s (see the ACL)", mid, user, reason_code)

    def _on_message(self, client: mqtt.Client, userdata: Any, msg: mqtt.MQTTMessage) -> None:
        self._dispatch(msg)

    def _send_subscribe(self, sub: Subscription) -> None:
        if self._client is not None:
            self._client.subscribe(sub.filter, qos=sub.qos)

    # ---- transport ----------------------------------------------------------------------------
    def ack(self, msg: RawMessage) -> None:
        client = self._client
        # not connected: the ack could not be sent anyway; the broker redelivers the message to the
        # persistent session on reconnect and the caller drops the duplicate
        if client is not None and msg.qos > 0 and self.connected.is_set():
            client.ack(msg.mid, msg.qos)

    def publish_raw(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 1,
        retain: bool = False,
        wait_s: float | None = None,
        expiry_s: int | None = None,
    ) -> mqtt.MQTTMessageInfo:
        if self._client is None:
            raise RuntimeError("bus not started")
        props = None
        if expiry_s:
            props = Properties(PacketTypes.PUBLISH)
            props.MessageExpiryInterval = int(expiry_s)
        info = self._client.publish(topic, payload, qos=qos, retain=retain, properties=props)
        if info.rc == mqtt.MQTT_ERR_QUEUE_SIZE:
            self._queue_refused(topic)
            return info
        if wait_s is not None:
            try:
                info.wait_for_publish(wait_s)
            except (RuntimeError, ValueError) as exc:
                log.warning("publish to %s not queued: %s", topic, exc)
        return info


def _no_delay(client: mqtt.Client) -> None:
    """TCP_NODELAY: with Nagle on, a small event sent while earlier telemetry is still unacknowledged
    waits for the peer's delayed ACK, ~40 ms on Linux (measured: motor cmd -> accepted 43 ms -> 4 ms,
    with the broker's set_tcp_nodelay too)."""
    sock = client.socket()
    try:
        # a plain TCP socket (a TLS one is an ssl.SSLSocket, a socket subclass: it takes the option too)
        if isinstance(sock, socket.socket) and sock.family in (socket.AF_INET, socket.AF_INET6):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except OSError:
        pass
