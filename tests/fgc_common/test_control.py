"""fgc_common.control: the one control exchange — codes and bounds the schema is generated from, builders
that refuse what the schema refuses, and a client that matches each answer by its correlation id."""

from __future__ import annotations

import json
import threading

import pytest

from fgc_common import control
from fgc_common.registry import EventType
from fgc_contracts import codegen
from fgc_testing.fakebus import FakeBroker, FakeBus


def test_the_schema_holds_the_modules_codes_and_bounds():
    schema = json.loads((codegen.REPO / codegen.CONTROL_SET_SCHEMA).read_text())["properties"]
    assert schema["control_code"]["enum"] == [int(c) for c in control.ControlCode] == [0, 1]
    assert schema["interval_s"]["maximum"] == control.MAX_INTERVAL_S
    assert (schema["target_hdg"]["minimum"], schema["target_hdg"]["exclusiveMaximum"]) == (
        control.HEADING_MIN,
        control.HEADING_MAX,
    )


def test_builders_make_requests_the_schema_takes_and_refuse_what_it_refuses():
    assert control.scan() == {"control_code": 0}
    assert control.point(135) == {"control_code": 1, "target_hdg": 135.0}
    assert control.interval(control.MAX_INTERVAL_S) == {"interval_s": control.MAX_INTERVAL_S}
    assert (control.pause(), control.resume()) == ({"active": False}, {"active": True})
    for bad in (lambda: control.point(360), lambda: control.point(float("nan")), lambda: control.interval(0)):
        with pytest.raises(control.RequestError):
            bad()
    with pytest.raises(control.RequestError, match="interval_s"):
        control.interval(control.MAX_INTERVAL_S + 1)
    with pytest.raises(control.RequestError):
        control.check({"control_cod": 1})  # a field the schema does not name


def _answering_scheduler(broker: FakeBroker) -> FakeBus:
    """A stand-in that answers every request, the second one first (answers come in any order)."""
    bus = FakeBus(broker, "rig1", "scheduler")
    held: list[dict] = []

    def on_set(ev) -> None:
        held.append(ev.data)
        if len(held) == 2:
            for data in reversed(held):
                bus.publish(
                    EventType.CONTROL_RESULT,
                    {"correlation_id": data["correlation_id"], "request_id": ev.id, "accepted": "active" in data},
                )

    bus.subscribe_event(EventType.CONTROL_SET, on_set)
    return bus


def test_concurrent_requests_each_get_their_own_answer_by_correlation_id():
    broker = FakeBroker()
    scheduler = _answering_scheduler(broker)
    operator = FakeBus(broker, "rig1", "operator")
    client = control.ControlClient(operator, timeout_s=5.0, prefix="t")
    scheduler.start()
    operator.start()
    answers: dict[str, dict] = {}
    threads = [
        threading.Thread(target=lambda n=n, r=r: answers.__setitem__(n, client.send(r)))
        for n, r in (("pause", control.pause()), ("scan", control.scan()))
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    operator.stop()
    scheduler.stop()
    assert answers["pause"]["accepted"] is True and answers["scan"]["accepted"] is False
    assert answers["pause"]["correlation_id"].startswith("t-")
    assert answers["pause"]["correlation_id"] != answers["scan"]["correlation_id"]


def test_no_answer_and_no_connection_are_control_unavailable():
    broker = FakeBroker()
    operator = FakeBus(broker, "rig1", "operator")
    client = control.ControlClient(operator, timeout_s=0.2)
    with pytest.raises(control.ControlUnavailable, match="not connected"):
        client.send(control.pause())
    operator.start()
    with pytest.raises(control.ControlUnavailable, match="no answer on fgc/rig1/control/result"):
        client.send(control.pause())
    operator.stop()
    sent = broker.sent_by("operator", EventType.CONTROL_SET)
    assert len(sent) == 1  # the unconnected try sent nothing
