"""Everything a bus does apart from moving bytes: topics, envelopes, validation, subscriptions, dispatch.

`fgc_common.bus.Bus` (paho-mqtt against a real broker) and `fgc_testing.fakebus.FakeBus` (in memory, for
shell tests) are this class plus a transport, so whichever carries a message, it is validated, rejected
(an fgc.error event, then the subscription's on_invalid hook) and delivered by the same code.

A transport supplies start(), stop(), publish_raw(), ack() and _send_subscribe(), calls _connected()
once a connection is up and _dispatch() for every message it receives, and _queue_refused() for a
publish its bounded outgoing queue could not take.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from . import __version__, registry
from .clock import rfc3339_ms
from .envelope import Sequencer, make_envelope, source_for
from .registry import ErrorCode, EventType
from .schemas import MAX_PAYLOAD_BYTES, InvalidMessage, SchemaStore, check_channel, store

log = logging.getLogger("fgc.common.bus_base")

ERROR_INPUT_CHARS = registry.ERROR_FIELD_CHARS
STATUS = registry.kind(EventType.SERVICE_STATUS)  # the retained status and its last will: QoS and retain


class RawMessage(Protocol):
    """What a raw handler receives (paho's MQTTMessage has these, and so has FakeBus's Message)."""

    @property
    def topic(self) -> str: ...
    @property
    def payload(self) -> bytes | bytearray: ...
    @property
    def retain(self) -> bool: ...
    @property
    def qos(self) -> int: ...
    @property
    def mid(self) -> int: ...


class PublishInfo(Protocol):
    """What a publish returns (paho's MQTTMessageInfo, FakeBus's FakePublishInfo)."""

    def is_published(self) -> bool: ...
    def wait_for_publish(self, timeout: float | None = None) -> None: ...


@dataclass
class Event:
    """A validated message as a handler sees it."""

    topic: str
    envelope: dict[str, Any]
    retained: bool
    payload: bytes

    @property
    def type(self) -> str:
        return str(self.envelope["type"])

    @property
    def data(self) -> dict[str, Any]:
        data: dict[str, Any] = self.envelope["data"]
        return data

    @property
    def id(self) -> str:
        return str(self.envelope["id"])


@dataclass(frozen=True)
class Rejection:
    """Why a message was refused, as an on_invalid hook sees it (after the fgc.error went out)."""

    code: str
    reason: str
    # the payload decoded, when it was a JSON object (so a hook can correlate an answer without parsing)
    document: dict[str, Any] | None


Handler = Callable[[Event], None]
RawHandler = Callable[[RawMessage], None]
InvalidHandler = Callable[[Rejection, RawMessage], None]


def acknowledged(info: PublishInfo) -> bool:
    """True once the broker acknowledged the publish; False while pending or when it was never queued
    (a full outgoing queue, no connection), where paho's is_published() raises instead."""
    try:
        return info.is_published()
    except (ValueError, RuntimeError):
        return False


MATCH_CACHE_TOPICS = 4096  # distinct topics whose matching subscriptions a bus remembers


def topic_matches(topic_filter: str, topic: str) -> bool:
    """MQTT wildcard matching ('+' one level, '#' the rest); '$' topics only match filters naming them."""
    if topic.startswith("$") != topic_filter.startswith("$"):
        return False
    want, have = topic_filter.split("/"), topic.split("/")
    for i, part in enumerate(want):
        if part == "#":
            return True
        if i >= len(have) or (part != "+" and part != have[i]):
            return False
    return len(want) == len(have)


@dataclass
class Subscription:
    filter: str  # what is sent to the broker (may be $share/<group>/...)
    match: str  # what a received topic is matched against
    qos: int
    handler: Handler | None = None
    raw_handler: RawHandler | None = None
    accept: frozenset[str] | None = None
    on_invalid: InvalidHandler | None = None
    retained_only: bool = False  # only the broker's retained copy (a restore at start); live ones skipped

    @property
    def shared(self) -> bool:
        return self.filter != self.match


@dataclass
class BusOptions:
    persistent: bool = False  # clean start off + session expiry: the broker queues while we are down
    session_expiry_s: int = 7 * 24 * 3600
    client_id: str | None = None  # default fgc-<rig>-<service>
    max_inflight: int = 100
    manual_ack: bool = False  # raw handlers ack QoS 1 messages themselves (Bus.ack) once durable (recorder)
    announce: bool = True  # retained online status + offline will; off for short-lived tools (the CLI)
    # the outgoing queue (messages not yet sent or in flight, also while disconnected); beyond it a
    # publish fails at once, is logged and counted in queue_full, and the caller keeps its durable
    # copy (the encoder its spool file) and retries
    max_queued: int = 10_000
    status_extra: dict[str, Any] = field(default_factory=dict)


class BusBase:
    """The transport-independent part of a bus client; see the module docstring."""

    def __init__(
        self,
        rig: str,
        service: str,
        *,
        config_digest: str = "",
        options: BusOptions | None = None,
        schemas: SchemaStore | None = None,
        version: str = __version__,
    ):
        self.rig = rig
        self.service = service
        self.source = source_for(rig, service)
        self.options = options or BusOptions()
        self.schemas = schemas or store()
        self.version = version
        self.config_digest = config_digest
        self.client_id = self.options.client_id or f"fgc-{rig}-{service}"
        self.connected = threading.Event()
        self.on_connect_hooks: list[Callable[[], None]] = []
        self._sequence = Sequencer()
        self._subs: list[Subscription] = []
        # topic -> the subscriptions it matches, for the current list (cleared when it changes or grows
        # past MATCH_CACHE_TOPICS): a rig has a few dozen topics, and matching every filter against every
        # message was a tenth of a receiving process's time at 10,000 messages/s (docs/performance.md)
        self._matches: dict[str, tuple[Subscription, ...]] = {}
        self._lock = threading.Lock()
        self._started_at = rfc3339_ms()
        self._stopping = False
        self.queue_full = 0  # publishes refused because the outgoing queue was full

    # ---- the transport (a subclass) ------------------------------------------------------------
    def start(self, wait_s: float | None = None) -> None:
        raise NotImplementedError

    def stop(self, reason: str = "shutdown") -> None:
        raise NotImplementedError

    def publish_raw(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 1,
        retain: bool = False,
        wait_s: float | None = None,
        expiry_s: int | None = None,
    ) -> PublishInfo:
        """expiry_s: MQTT v5 message expiry, so the broker drops a command nobody took in time."""
        raise NotImplementedError

    def ack(self, msg: RawMessage) -> None:
        """With BusOptions(manual_ack=True): acknowledge a message a raw handler took, once it is durable.

        Acks must be sent in the order the messages arrived (MQTT requires it for QoS 1).
        """
        raise NotImplementedError

    def _send_subscribe(self, sub: Subscription) -> None:
        """Send one SUBSCRIBE (called while connected)."""
        raise NotImplementedError

    # ---- topics -------------------------------------------------------------------------------
    def topic(self, event_type: str, **params: str) -> str:
        k = registry.kind(event_type)
        if "service" in k.params:
            params.setdefault("service", self.service)
        return k.topic_for(self.rig, **params)

    def filter(self, event_type: str, **params: str) -> str:
        return registry.kind(event_type).filter_for(self.rig, **params)

    # ---- connection ------------------------------------------------------------------------------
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

    def _connected(self) -> None:
        """A connection is up: renew every subscription, announce online, run the on-connect hooks."""
        with self._lock:
            subs = list(self._subs)
        for sub in subs:
            self._send_subscribe(sub)
        if self.options.announce:
            self.publish_raw(
                self.topic(EventType.SERVICE_STATUS),
                self._status_payload("online", None, self._sequence.next()),
                qos=STATUS.qos,
                retain=STATUS.retain,
            )
        self.connected.set()
        for hook in self.on_connect_hooks:
            try:
                hook()
            except Exception:  # a hook must not take the network thread down
                log.exception("on-connect hook failed")

    # ---- subscribe ----------------------------------------------------------------------------
    def subscribe(
        self,
        topic_filter: str,
        handler: Handler,
        *,
        accept: set[str] | frozenset[str] | None = None,
        qos: int = 1,
        share_group: str | None = None,
        on_invalid: InvalidHandler | None = None,
        retained_only: bool = False,
    ) -> None:
        """Deliver validated events on topic_filter to handler; everything invalid becomes fgc.error
        (and then, when given, on_invalid(rejection, message) is called, e.g. to answer a request)."""
        self._add(
            Subscription(
                self._shared(topic_filter, share_group),
                topic_filter,
                qos,
                handler=handler,
                accept=frozenset(map(str, accept)) if accept is not None else None,
                on_invalid=on_invalid,
                retained_only=retained_only,
            )
        )

    def subscribe_raw(self, topic_filter: str, handler: RawHandler, *, qos: int = 1) -> None:
        """Deliver every message unvalidated (the recorder stores what it was given)."""
        self._add(Subscription(topic_filter, topic_filter, qos, raw_handler=handler))

    def subscribe_event(
        self,
        event_type: str,
        handler: Handler,
        *,
        share_group: str | None = None,
        on_invalid: InvalidHandler | None = None,
        retained_only: bool = False,
        **params: str,
    ) -> None:
        """Subscribe to the registry's channel of one event type (parameters not given become '+')."""
        k = registry.kind(event_type)
        self.subscribe(
            k.filter_for(self.rig, **params),
            handler,
            accept={event_type},
            qos=k.qos,
            share_group=share_group,
            on_invalid=on_invalid,
            retained_only=retained_only,
        )

    @staticmethod
    def _shared(topic_filter: str, group: str | None) -> str:
        return f"$share/{group}/{topic_filter}" if group else topic_filter

    def _add(self, sub: Subscription) -> None:
        with self._lock:
            self._subs.append(sub)
            self._matches = {}
        if self.connected.is_set():
            self._send_subscribe(sub)

    # ---- receive ------------------------------------------------------------------------------
    def _dispatch(self, msg: RawMessage) -> None:
        """One received message to every matching subscription; a failing handler becomes fgc.error."""
        topic = msg.topic  # paho decodes it on every access
        subs = self._matches.get(topic)
        if subs is None:
            with self._lock:
                subs = tuple(s for s in self._subs if topic_matches(s.match, topic))
                if len(self._matches) >= MATCH_CACHE_TOPICS:
                    self._matches = {}  # a flood of distinct topics: start over rather than grow
                self._matches[topic] = subs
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

    def _deliver(self, sub: Subscription, msg: RawMessage) -> None:
        if sub.retained_only and not msg.retain:
            return  # a live copy (e.g. the echo of our own publish, or a retained message being cleared)
        try:
            env = self.schemas.parse(msg.payload, MAX_PAYLOAD_BYTES)
            if sub.accept is not None and env["type"] not in sub.accept:
                raise InvalidMessage(
                    ErrorCode.INPUT_UNEXPECTED_TYPE,
                    f"type {env['type']!r} not accepted on {sub.match} (expected {sorted(sub.accept)})",
                    document=env,
                )
            check_channel(env, msg.topic, bool(msg.retain), self.rig)
        except InvalidMessage as exc:
            if msg.topic == self.topic(EventType.ERROR):
                log.warning("ignoring invalid message on the error topic: %s", exc)
                return
            log.warning("rejected message on %s: %s", msg.topic, exc)
            self.error(exc.code, str(exc), topic=msg.topic, input=msg.payload)
            if sub.on_invalid is not None:
                document = exc.document if isinstance(exc.document, dict) else None
                sub.on_invalid(Rejection(exc.code, str(exc), document), msg)
            return
        assert sub.handler is not None
        sub.handler(Event(msg.topic, env, bool(msg.retain), bytes(msg.payload)))

    # ---- publish ------------------------------------------------------------------------------
    def publish(
        self,
        event_type: str,
        data: dict[str, Any],
        *,
        wait_s: float | None = None,
        **params: str,
    ) -> PublishInfo:
        """Wrap data in an envelope, validate it, publish with the registry's QoS, retain flag and
        (commands) message expiry.

        With wait_s, block until the broker acknowledged (QoS 1) or the time ran out; check
        `acknowledged(info)` before dropping a durable copy.
        """
        k = registry.kind(event_type)
        env = self.envelope(event_type, data)
        return self.publish_envelope(
            self.topic(event_type, **params), env, qos=k.qos, retain=k.retain, wait_s=wait_s, expiry_s=k.expiry_s
        )

    def envelope(self, event_type: str, data: dict[str, Any]) -> dict[str, Any]:
        """A validated envelope with this bus's source and next sequence number, not yet sent (the
        encoder-worker writes it into the sidecar first and then publishes exactly it)."""
        env = make_envelope(self.source, registry.kind(event_type).type, data, self._sequence.next())
        self.schemas.validate_event(env)  # an invalid outgoing event is a bug: fail loudly
        return env

    def publish_envelope(
        self,
        topic: str,
        env: dict[str, Any],
        *,
        qos: int = 1,
        retain: bool = False,
        wait_s: float | None = None,
        expiry_s: int | None = None,
    ) -> PublishInfo:
        # allow_nan=False: Python would write NaN / Infinity, which no JSON reader (ours included) accepts
        payload = json.dumps(env, separators=(",", ":"), allow_nan=False).encode()
        return self.publish_raw(topic, payload, qos=qos, retain=retain, wait_s=wait_s, expiry_s=expiry_s)

    def _queue_refused(self, topic: str) -> None:
        """The transport's outgoing queue was full: count it, and log the first and every 1000th."""
        self.queue_full += 1
        if self.queue_full == 1 or self.queue_full % 1000 == 0:
            log.warning(
                "outgoing queue full (%d messages): publish to %s refused (%d so far)",
                self.options.max_queued,
                topic,
                self.queue_full,
            )

    def error(
        self,
        code: str,
        message: str,
        *,
        topic: str | None = None,
        input: bytes | bytearray | str | None = None,
        **extra: Any,
    ) -> None:
        """Publish an fgc.error event; the offending input is truncated."""
        data: dict[str, Any] = {
            "service": self.service,
            "code": str(code),
            "message": message[: registry.ERROR_MESSAGE_CHARS],
        }
        if topic is not None:
            data["topic"] = topic[: registry.ERROR_FIELD_CHARS]
        if input is not None:
            raw = input.encode("utf-8", "replace") if isinstance(input, str) else bytes(input)
            data["input_bytes"] = len(raw)
            data["input"] = raw[:ERROR_INPUT_CHARS].decode("utf-8", "replace")[:ERROR_INPUT_CHARS]
        data.update({k: v for k, v in extra.items() if v is not None})
        try:
            self.publish(EventType.ERROR, data)
        except Exception:
            log.exception("could not publish error event %s", code)
