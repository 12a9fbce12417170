"""An in-memory broker and bus for shell tests: FakeBus is BusBase (the real validation, envelopes,
dispatch and error events) over a FakeBroker that delivers synchronously instead of over TCP.

    broker = FakeBroker()
    svc = SchedulerService(cfg, bus=FakeBus(broker, "rig1", "scheduler"))
    operator = FakeBus(broker, "rig1", "operator", options=BusOptions(announce=False))
    svc.start(); operator.start()
    operator.publish(EventType.CONTROL_SET, {"active": False})   # delivered before publish returns
    assert [m.type for m in broker.sent_by("scheduler")] == [...]

Delivery happens on the publishing thread, in publish order (a handler that publishes queues its
message behind the one being delivered, as a broker would). What a broker keeps is kept: retained
messages (sent with retain=True to each new subscription, never to a shared one), the last will
(published by lose_connection()), one member of a $share group per message, reconnects that renew
every subscription; the client's outgoing queue while disconnected is bounded like paho's
(BusOptions.max_queued), and each publish records its message expiry (Sent.expiry_s). Sessions
(persistent queues across a disconnect) are not modelled; tests of those, and of anything else only a
broker shows, run against a real Mosquitto.
"""

from __future__ import annotations

import itertools
import json
import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from fgc_common import __version__
from fgc_common.bus_base import BusBase, BusOptions, RawMessage, Subscription, topic_matches
from fgc_common.registry import EventType
from fgc_common.schemas import SchemaStore

log = logging.getLogger("fgc.testing.fakebus")

T = TypeVar("T")


@dataclass
class Message:
    """A delivered message: the attributes of paho's MQTTMessage that fgc uses."""

    topic: str
    payload: bytes
    qos: int = 1
    retain: bool = False
    mid: int = 0


@dataclass(frozen=True)
class Sent:
    """One PUBLISH that reached the fake broker, as the publisher sent it."""

    client_id: str
    topic: str
    payload: bytes
    qos: int
    retain: bool
    will: bool = False  # published by the broker for a client that vanished
    test_input: bool = False  # injected by a test (FakeBroker.inject), possibly bad on purpose
    expiry_s: int | None = None  # the MQTT v5 message expiry the publisher set (commands)

    @property
    def envelope(self) -> dict[str, Any] | None:
        try:
            doc = json.loads(self.payload)
        except ValueError:
            return None
        return doc if isinstance(doc, dict) else None

    @property
    def type(self) -> str | None:
        env = self.envelope
        return None if env is None else env.get("type")

    @property
    def data(self) -> dict[str, Any]:
        env = self.envelope
        assert env is not None, f"not an envelope: {self.payload[:80]!r}"
        data: dict[str, Any] = env["data"]
        return data


class FakePublishInfo:
    """paho's MQTTMessageInfo, as far as fgc uses it."""

    def __init__(self, mid: int) -> None:
        self.mid = mid
        self._done = threading.Event()

    def _set(self) -> None:
        self._done.set()

    def is_published(self) -> bool:
        return self._done.is_set()

    def wait_for_publish(self, timeout: float | None = None) -> None:
        self._done.wait(timeout)


@dataclass
class _Delivery:
    message: Message
    targets: list[FakeBus] | None = None  # None: every client with a matching subscription


class FakeBroker:
    """Routes publishes between FakeBus clients; records every publish and every ack in order."""

    def __init__(self) -> None:
        self.sent: list[Sent] = []
        self.retained: dict[str, Message] = {}
        self.acks: list[tuple[str, int]] = []  # (client id, mid) of every PUBACK a client sent
        self.withhold_pubacks = False  # publishes are routed, but no publisher hears they arrived
        self.up = True
        self._clients: list[FakeBus] = []
        self._queue: deque[_Delivery] = deque()
        self._lock = threading.RLock()  # held while delivering: one delivery at a time, like one network thread
        self._changed = threading.Condition(self._lock)
        self._delivering = False
        self._holding = 0  # a client is mid-connect: what it subscribed to waits until it is done
        self._mids = itertools.count(1)
        self._share_turn: dict[str, int] = {}

    # ---- what tests look at ------------------------------------------------------------------
    def sent_by(self, service: str, event_type: str | None = None) -> list[Sent]:
        """Every envelope a service published (matched by its source fgc/<rig>/<service>), in order;
        a test's injected messages do not count, even in the service's name."""
        with self._lock:
            sent = list(self.sent)
        out = []
        for m in sent:
            env = m.envelope
            if m.test_input or env is None or not str(env.get("source", "")).endswith("/" + service):
                continue
            if event_type is None or env.get("type") == event_type:
                out.append(m)
        return out

    def wait_for(self, predicate: Callable[[], T], timeout: float = 10.0, what: str = "condition") -> T:
        """For shells with threads of their own: wait (without polling) until predicate() is truthy."""
        with self._changed:
            ok = self._changed.wait_for(predicate, timeout)
        if not ok:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        return ok

    # ---- what tests do -----------------------------------------------------------------------
    def inject(self, topic: str, payload: bytes | str, *, qos: int = 1, retain: bool = False) -> None:
        """A message from outside any service (a test, an operator's mosquitto_pub), bad on purpose or not."""
        raw = payload.encode() if isinstance(payload, str) else payload
        self._publish(None, topic, raw, qos, retain, test_input=True)

    def go_down(self) -> None:
        """The broker stops: every client is disconnected (no wills: nobody vanished, the broker did)."""
        with self._lock:
            self.up = False
            clients = list(self._clients)
        for c in clients:
            c._lost()

    def come_up(self) -> None:
        """The broker is back (retained messages kept): every started client reconnects by itself."""
        with self._lock:
            self.up = True
            clients = list(self._clients)
        for c in clients:
            c._try_connect()

    # ---- used by FakeBus ---------------------------------------------------------------------
    def _attach(self, client: FakeBus) -> None:
        with self._lock:
            if client not in self._clients:
                self._clients.append(client)

    def _detach(self, client: FakeBus) -> None:
        with self._lock:
            if client in self._clients:
                self._clients.remove(client)

    def _publish(
        self,
        sender: FakeBus | None,
        topic: str,
        payload: bytes,
        qos: int,
        retain: bool,
        *,
        will: bool = False,
        test_input: bool = False,
        info: FakePublishInfo | None = None,
        expiry_s: int | None = None,
    ) -> None:
        with self._lock:
            client_id = "test" if sender is None else sender.client_id
            self.sent.append(Sent(client_id, topic, payload, qos, retain, will, test_input, expiry_s or None))
            if retain:
                if payload:
                    self.retained[topic] = Message(topic, payload, qos, True)
                else:
                    self.retained.pop(topic, None)  # an empty retained message clears the topic
            self._queue.append(_Delivery(Message(topic, payload, qos, False)))
            if info is not None and not self.withhold_pubacks:
                info._set()
            self._changed.notify_all()
            self._drain()

    def _subscribed(self, client: FakeBus, sub: Subscription) -> None:
        """A new subscription gets the retained messages it matches (never a shared one: MQTT 5)."""
        if sub.shared:
            return
        with self._lock:
            for topic, msg in list(self.retained.items()):
                if topic_matches(sub.match, topic):
                    self._queue.append(_Delivery(Message(topic, msg.payload, min(msg.qos, sub.qos), True), [client]))
            self._drain()

    def _ack(self, client: FakeBus, mid: int) -> None:
        with self._lock:
            self.acks.append((client.client_id, mid))
            self._changed.notify_all()

    def _drain(self) -> None:
        # the outermost call delivers everything queued; one made by a handler only queues (FIFO order)
        if self._delivering or self._holding:
            return
        self._delivering = True
        try:
            while self._queue:
                self._route(self._queue.popleft())
        finally:
            self._delivering = False
            self._changed.notify_all()

    def _route(self, d: _Delivery) -> None:
        msg = d.message
        clients = [c for c in (d.targets or self._clients) if c._link_up]
        receivers: dict[int, tuple[FakeBus, int]] = {}
        groups: dict[str, list[tuple[FakeBus, int]]] = {}
        for c in clients:
            for sub in c._subscriptions():
                if not topic_matches(sub.match, msg.topic):
                    continue
                if sub.shared and d.targets is None:
                    groups.setdefault(sub.filter, []).append((c, sub.qos))
                elif not sub.shared:
                    _, best = receivers.get(id(c), (c, 0))
                    receivers[id(c)] = (c, max(best, sub.qos))
        for key, members in groups.items():  # one member of each $share group, in turn
            turn = self._share_turn.get(key, 0)
            self._share_turn[key] = turn + 1
            c, q = members[turn % len(members)]
            _, best = receivers.get(id(c), (c, 0))
            receivers[id(c)] = (c, max(best, q))
        for c, sub_qos in receivers.values():
            c._receive(Message(msg.topic, msg.payload, min(msg.qos, sub_qos), msg.retain, next(self._mids)))
            self._changed.notify_all()


class FakeBus(BusBase):
    """The Bus interface over a FakeBroker (see the module docstring)."""

    def __init__(
        self,
        broker: FakeBroker,
        rig: str = "rig1",
        service: str = "test",
        *,
        config_digest: str = "",
        options: BusOptions | None = None,
        schemas: SchemaStore | None = None,
        version: str = __version__,
    ):
        super().__init__(rig, service, config_digest=config_digest, options=options, schemas=schemas, version=version)
        self.fake_broker = broker
        self._started = False
        self._link_up = False  # the connection itself; `connected` is set once on-connect work is done
        self._will: tuple[str, bytes] | None = None
        # QoS>0 sent while down: (topic, payload, qos, retain, info, expiry_s), at most options.max_queued
        self._pending: list[tuple[str, bytes, int, bool, FakePublishInfo, int | None]] = []
        self._mids = itertools.count(1)

    # ---- life -------------------------------------------------------------------------------
    def start(self, wait_s: float | None = None) -> None:
        if self.options.announce:
            self._will = (
                self.topic(EventType.SERVICE_STATUS),
                self._status_payload("offline", "connection lost", 0),
            )
        self._started = True
        self._stopping = False
        self.fake_broker._attach(self)
        self._try_connect()

    def stop(self, reason: str = "shutdown") -> None:
        self._stopping = True
        if not self._started:
            return
        if self.connected.is_set() and self.options.announce:
            self.publish_raw(
                self.topic(EventType.SERVICE_STATUS),
                self._status_payload("offline", reason, self._sequence.next()),
                qos=1,
                retain=True,
            )
        self._link_up = False
        self.connected.clear()
        self.fake_broker._detach(self)
        self._started = False

    def lose_connection(self) -> None:
        """The connection drops without a goodbye: the broker publishes the last will; we reconnect
        when reconnect() is called (a real client retries by itself)."""
        if self._will is not None and self._link_up:
            topic, payload = self._will
            self._link_up = False
            self.connected.clear()
            self.fake_broker._publish(self, topic, payload, 1, True, will=True)
        self._lost()

    def reconnect(self) -> None:
        self._try_connect()

    def _lost(self) -> None:
        was_up, self._link_up = self._link_up, False
        self.connected.clear()
        if was_up and not self._stopping:
            log.warning("fake broker: %s disconnected", self.client_id)

    def _try_connect(self) -> None:
        broker = self.fake_broker
        with broker._lock:
            if not self._started or self._link_up or not broker.up:
                return
            self._link_up = True
            # as on a real connection, messages the subscriptions bring (retained ones) are delivered
            # after the on-connect work (renewed subscriptions, online status, hooks) is done
            broker._holding += 1
            try:
                self._connected()
                pending, self._pending = self._pending, []
                for topic, payload, qos, retain, info, expiry_s in pending:  # what paho kept while we were away
                    broker._publish(self, topic, payload, qos, retain, info=info, expiry_s=expiry_s)
            finally:
                broker._holding -= 1
            broker._drain()

    def _subscriptions(self) -> list[Subscription]:
        with self._lock:
            return list(self._subs)

    def _send_subscribe(self, sub: Subscription) -> None:
        self.fake_broker._subscribed(self, sub)

    def _receive(self, msg: Message) -> None:
        self._dispatch(msg)
        if not self.options.manual_ack and msg.qos > 0:
            self.fake_broker._ack(self, msg.mid)

    # ---- transport ----------------------------------------------------------------------------
    def publish_raw(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 1,
        retain: bool = False,
        wait_s: float | None = None,
        expiry_s: int | None = None,
    ) -> FakePublishInfo:
        if not self._started:
            raise RuntimeError("bus not started")
        info = FakePublishInfo(next(self._mids))
        if self._link_up:
            self.fake_broker._publish(self, topic, payload, qos, retain, info=info, expiry_s=expiry_s)
        elif qos > 0:
            if len(self._pending) >= self.options.max_queued:  # as paho: refused at once, never acknowledged
                self._queue_refused(topic)
                return info
            self._pending.append((topic, payload, qos, retain, info, expiry_s))
        if wait_s is not None:
            info.wait_for_publish(wait_s)
        return info

    def ack(self, msg: RawMessage) -> None:
        if msg.qos > 0 and self._link_up:
            self.fake_broker._ack(self, msg.mid)
