"""The bus client against a real Mosquitto, for what only a broker shows: the retained status and the
last will, reconnect with re-subscription, a persistent session queueing while the client is away.
Validation, error events and dispatch are BusBase's, tested once on the FakeBus (tests/fgc_testing/test_fakebus.py)."""

from __future__ import annotations

from fgc_common.bus import Bus, BusOptions, acknowledged
from fgc_common.config import BrokerSettings
from fgc_common.schemas import store


def make_bus(broker, service="test_svc", **opts) -> Bus:
    # a test-only broker user of that name (tests/harness/broker.py)
    return Bus(broker.client_settings(service, keepalive_s=5), "rig1", service, options=BusOptions(**opts))


def test_online_status_is_retained_and_last_will_marks_offline(broker, probe):
    bus = make_bus(broker)
    bus.start(wait_s=5)
    status = probe.wait_type("fgc.service.status.v1", where=lambda m: m.topic == "fgc/rig1/test_svc/status")
    assert status[-1].data["state"] == "online"
    store().validate_event(status[-1].json)
    # kill the connection without a clean disconnect: the broker must publish the will
    bus._client._sock.close()  # simulate a network loss from the client side
    probe.wait_type("fgc.service.status.v1", where=lambda m: m.data["state"] == "offline", timeout=20)
    bus.stop()


def test_reconnects_and_resubscribes_after_broker_restart(broker, probe):
    bus = make_bus(broker)
    got: list = []
    bus.subscribe_event("fgc.control.set.v1", got.append)
    bus.start(wait_s=5)
    broker.restart()
    assert bus.connected.wait(30), "bus did not reconnect"
    from tests.harness.bus_probe import Probe

    p2 = Probe(broker.host, broker.port, client_id="probe2")
    p2.send("fgc/rig1/control/set", "fgc.control.set.v1", {"interval_s": 3})
    p2.wait_for(lambda _: len(got) == 1, timeout=10, what="delivery after reconnect")
    p2.close()
    bus.stop()


def test_persistent_session_queues_while_down(broker, probe):
    bus = make_bus(broker, service="queued", persistent=True)
    got: list = []
    bus.subscribe_event("fgc.control.set.v1", got.append)
    bus.start(wait_s=5)
    bus.stop()
    for i in range(3):
        probe.send("fgc/rig1/control/set", "fgc.control.set.v1", {"interval_s": i + 1})
    bus2 = make_bus(broker, service="queued", persistent=True)
    bus2.subscribe_event("fgc.control.set.v1", got.append)
    bus2.start(wait_s=5)
    probe.wait_for(lambda _: len(got) == 3, timeout=10, what="queued messages")
    assert [e.data["interval_s"] for e in got] == [1, 2, 3]
    bus2.stop()


def test_commands_carry_their_message_expiry_and_other_events_none(broker):
    from tests.harness.bus_probe import RawClient

    sub = RawClient(broker.host, broker.port, *broker.login("expiry-probe"), client_id="test_expiry-probe").connect()
    sub.subscribe("fgc/rig1/motor/cmd")
    sub.subscribe("fgc/rig1/control/result")
    bus = make_bus(broker, service="scheduler")
    bus.start(wait_s=5)
    try:
        bus.publish("fgc.motor.cmd.v1", {"command_id": "e1", "action": "stop"}, wait_s=5)
        bus.publish("fgc.control.result.v1", {"correlation_id": "c", "accepted": True}, wait_s=5)
        sub.wait(lambda: len(sub.messages) == 2, 10, "the command and the result")
        expiry = {m.topic: getattr(m.properties, "MessageExpiryInterval", None) for m in sub.messages}
        # the broker forwards the remaining lifetime: at most the registry's 5 s
        assert 0 < expiry["fgc/rig1/motor/cmd"] <= 5
        assert expiry["fgc/rig1/control/result"] is None
    finally:
        bus.stop()
        sub.close()


def test_a_full_outgoing_queue_refuses_at_once_and_is_counted():
    from tests.harness.broker import free_port

    bus = Bus(BrokerSettings(port=free_port(), keepalive_s=5), "rig1", "test_svc", options=BusOptions(max_queued=3))
    bus.start()  # nothing listens there: paho keeps the publishes queued
    try:
        infos = [bus.publish("fgc.error.v1", {"service": "test_svc", "code": "handler.exception", "message": "x"})
                 for _ in range(6)]  # fmt: skip
        assert bus.queue_full >= 3
        assert not any(acknowledged(i) for i in infos)  # the encoder keeps its spool file and retries
    finally:
        bus.stop()
