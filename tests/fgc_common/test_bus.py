"""The bus client against a real Mosquitto: status + last will, validation, error events, reconnect."""

from __future__ import annotations

import pytest

from fgc_common.bus import Bus, BusOptions
from fgc_common.schemas import store


def make_bus(broker, service="test_svc", **opts) -> Bus:
    # a test-only broker user of that name (tests/fixtures/broker.py)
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


def test_invalid_inputs_become_error_events_and_valid_ones_reach_the_handler(broker, probe):
    bus = make_bus(broker)
    got: list = []
    bus.subscribe_event("fgc.control.set.v1", got.append)
    bus.start(wait_s=5)
    probe.wait_type("fgc.service.status.v1")
    topic = "fgc/rig1/control/set"
    probe.send_raw(topic, b"{not json")
    probe.send_raw(topic, b'{"specversion": "1.0"}')
    probe.send_raw(topic, b"x" * (65 * 1024))
    probe.send_raw(topic, b'{"a": NaN}')
    probe.send(topic, "fgc.control.set.v1", {"control_code": 7})
    probe.send(topic, "fgc.motor.cmd.v1", {"command_id": "c1", "action": "stop"})
    probe.send(topic, "fgc.control.set.v1", {"control_code": 1, "target_hdg": 90.0})
    errors = probe.wait_type("fgc.error.v1", count=6)
    codes = [e.data["code"] for e in errors]
    assert codes == [
        "input.malformed_json",
        "input.invalid_envelope",
        "input.too_large",
        "input.malformed_json",
        "input.invalid_data",
        "input.unexpected_type",
    ]
    for e in errors:
        store().validate_event(e.json)
        assert len(e.data.get("input", "")) <= 1000
    probe.wait_for(lambda _: len(got) == 1, what="the valid request")
    assert got[0].data == {"control_code": 1, "target_hdg": 90.0}
    bus.stop()


def test_handler_exception_is_reported_and_the_bus_keeps_working(broker, probe):
    bus = make_bus(broker)
    calls: list = []

    def handler(event):
        calls.append(event)
        if len(calls) == 1:
            raise RuntimeError("boom")

    bus.subscribe_event("fgc.control.set.v1", handler)
    bus.start(wait_s=5)
    probe.wait_type("fgc.service.status.v1")
    probe.send("fgc/rig1/control/set", "fgc.control.set.v1", {"active": False})
    probe.send("fgc/rig1/control/set", "fgc.control.set.v1", {"active": True})
    err = probe.wait_type("fgc.error.v1")[0]
    assert err.data["code"] == "handler.exception" and "boom" in err.data["message"]
    probe.wait_for(lambda _: len(calls) == 2, what="second delivery")
    bus.stop()


def test_publish_refuses_schema_invalid_data(broker):
    bus = make_bus(broker)
    bus.start(wait_s=5)
    with pytest.raises(ValueError):
        bus.publish("fgc.motor.cmd.v1", {"command_id": "x", "action": "fly"})
    bus.stop()


def test_sequence_counts_per_source_and_envelopes_validate(broker, probe):
    bus = make_bus(broker)
    bus.start(wait_s=5)
    for i in range(5):
        bus.publish("fgc.motor.cmd.v1", {"command_id": f"c{i}", "action": "stop"}, wait_s=5)
    cmds = probe.wait_type("fgc.motor.cmd.v1", count=5)
    seqs = [m.json["sequence"] for m in cmds]
    assert seqs == sorted(seqs) and len(set(seqs)) == 5 and seqs[-1] - seqs[0] == 4
    ids = {m.json["id"] for m in cmds}
    assert len(ids) == 5
    bus.stop()


def test_reconnects_and_resubscribes_after_broker_restart(broker, probe):
    bus = make_bus(broker)
    got: list = []
    bus.subscribe_event("fgc.control.set.v1", got.append)
    bus.start(wait_s=5)
    broker.restart()
    assert bus.connected.wait(30), "bus did not reconnect"
    from tests.fixtures.bus_probe import Probe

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
