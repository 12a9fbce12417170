"""FakeBus: the real bus's interface and validation over an in-memory broker that delivers at once."""

from __future__ import annotations

import inspect
import json
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest

from fgc_common import registry
from fgc_common.bus import Bus, Rejection, topic_matches
from fgc_common.bus_base import BusOptions
from fgc_common.envelope import make_envelope
from fgc_common.registry import ErrorCode, EventType
from fgc_common.schemas import store
from fgc_testing.fakebus import FakeBroker, FakeBus

CONTROL_TOPIC = "fgc/rig1/control/set"
SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"


def bus(broker: FakeBroker, service: str = "svc", **options) -> FakeBus:
    b = FakeBus(broker, "rig1", service, options=BusOptions(**options))
    return b


def envelope(event_type: str, data: dict, source: str = "fgc/rig1/tester") -> bytes:
    return json.dumps(make_envelope(source, event_type, data, 1)).encode()


def test_the_public_interface_is_the_real_buses():
    transport_only = {"broker"}  # Bus: the broker settings; FakeBus has fake_broker instead
    for name, member in inspect.getmembers(Bus):
        if name.startswith("_") or name in transport_only:
            continue
        assert hasattr(FakeBus, name), name
        if callable(member):
            assert inspect.signature(getattr(FakeBus, name)).parameters.keys() == (
                inspect.signature(member).parameters.keys()
            ), name
    b = bus(FakeBroker())
    for attr in ("connected", "on_connect_hooks", "rig", "service", "source", "options", "schemas", "client_id"):
        assert hasattr(b, attr), attr


@pytest.mark.parametrize(
    "topic_filter,topic",
    [
        ("fgc/#", "fgc/rig1/motor/cmd"),
        ("fgc/#", "fgc"),
        ("fgc/+/motor/cmd", "fgc/rig1/motor/cmd"),
        ("fgc/+/motor/cmd", "fgc/rig1/motor/event"),
        ("fgc/+/camera/+/frame", "fgc/rig1/camera/cam0/frame"),
        ("fgc/+/camera/+/frame", "fgc/rig1/camera/cmd/trigger"),
        ("fgc/rig1/+", "fgc/rig1/a/b"),
        ("+/+", "/x"),
        ("#", "$SYS/broker/uptime"),
        ("$SYS/#", "$SYS/broker/uptime"),
        ("a/b", "a/b/c"),
        ("a/b/#", "a/b"),
        ("+", ""),
    ],
)
def test_topic_matching_agrees_with_paho(topic_filter: str, topic: str):
    assert topic_matches(topic_filter, topic) == mqtt.topic_matches_sub(topic_filter, topic)


def test_invalid_input_is_rejected_with_the_real_codes_and_the_hook_runs_after_the_error():
    broker = FakeBroker()
    b = bus(broker)
    got, seen = [], []

    def on_invalid(rejection: Rejection, msg) -> None:
        # the fgc.error is out before the hook runs
        seen.append((rejection.code, rejection.document is not None, len(broker.sent_by("svc", EventType.ERROR))))

    b.subscribe_event(EventType.CONTROL_SET, got.append, on_invalid=on_invalid)
    b.start()
    for payload in (
        b"{not json",
        b'{"specversion": "1.0"}',
        b"x" * (65 * 1024),
        b'{"a": NaN}',
        envelope(EventType.CONTROL_SET, {"control_code": 7}),
        envelope(EventType.MOTOR_CMD, {"command_id": "c1", "action": "stop"}),
        envelope(EventType.CONTROL_SET, {"control_code": 1, "target_hdg": 90.0}),
    ):
        broker.inject(CONTROL_TOPIC, payload)
    errors = broker.sent_by("svc", EventType.ERROR)
    assert [e.data["code"] for e in errors] == [
        ErrorCode.INPUT_MALFORMED_JSON,
        ErrorCode.INPUT_INVALID_ENVELOPE,
        ErrorCode.INPUT_TOO_LARGE,
        ErrorCode.INPUT_MALFORMED_JSON,
        ErrorCode.INPUT_INVALID_DATA,
        ErrorCode.INPUT_UNEXPECTED_TYPE,
    ]
    assert all(e.data["topic"] == CONTROL_TOPIC and len(e.data["input"]) <= registry.ERROR_FIELD_CHARS for e in errors)
    assert seen == [
        ("input.malformed_json", False, 1),
        ("input.invalid_envelope", True, 2),
        ("input.too_large", False, 3),
        ("input.malformed_json", False, 4),
        ("input.invalid_data", True, 5),
        ("input.unexpected_type", True, 6),
    ]
    assert [e.data for e in got] == [{"control_code": 1, "target_hdg": 90.0}]
    for m in broker.sent_by("svc"):
        store().validate_event(m.envelope)


def test_status_will_and_reconnect():
    broker = FakeBroker()
    b = bus(broker, status_extra={"instance": "x"})
    hooks: list[str] = []
    b.on_connect_hooks.append(lambda: hooks.append("up"))
    b.start()
    assert b.connected.is_set() and hooks == ["up"]
    status = broker.retained["fgc/rig1/svc/status"]
    assert json.loads(status.payload)["data"]["state"] == "online"
    b.lose_connection()
    will = broker.sent[-1]
    assert will.will and will.retain and will.data["state"] == "offline" and will.envelope["sequence"] == 0
    assert not b.connected.is_set()
    b.reconnect()
    assert hooks == ["up", "up"] and json.loads(broker.retained["fgc/rig1/svc/status"].payload)["data"]["state"]
    b.stop("bye")
    last = broker.sent_by("svc")[-1]
    assert (last.data["state"], last.data["reason"], last.retain) == ("offline", "bye", True)
    with pytest.raises(RuntimeError):
        b.publish(EventType.MOTOR_CMD, {"command_id": "c", "action": "stop"})


def test_retained_messages_reach_new_subscriptions_after_the_on_connect_work():
    broker = FakeBroker()
    broker.inject("fgc/rig1/scheduler/state", b"old", retain=True)
    broker.inject("fgc/rig1/scheduler/state", b"", retain=True)  # cleared
    broker.inject(
        "fgc/rig1/camera/cam0/status", envelope(EventType.CAMERA_STATUS, {"label": "cam0", "online": True}), retain=True
    )
    b = bus(broker)
    order: list[str] = []
    b.subscribe_event(EventType.CAMERA_STATUS, lambda ev: order.append(f"status retained={ev.retained}"))
    b.on_connect_hooks.append(lambda: order.append("connected"))
    b.start()
    assert order == ["connected", "status retained=True"]
    assert "fgc/rig1/scheduler/state" not in broker.retained
    broker.inject("fgc/rig1/camera/cam0/status", envelope(EventType.CAMERA_STATUS, {"label": "cam0", "online": False}))
    assert order[-1] == "status retained=False"


def test_retained_only_skips_live_copies_before_validating():
    broker = FakeBroker()
    b = bus(broker)
    got: list = []
    b.subscribe_event(EventType.SCHEDULER_STATE, got.append, retained_only=True)
    b.start()
    broker.inject("fgc/rig1/scheduler/state", b"{live garbage")
    broker.inject("fgc/rig1/scheduler/state", b"", retain=True)
    assert got == [] and broker.sent_by("svc", EventType.ERROR) == []


def test_shared_subscriptions_take_turns_and_get_no_retained_messages():
    broker = FakeBroker()
    frame_topic = "fgc/rig1/camera/cam0/frame"
    example = json.loads((SCHEMAS / "examples" / EventType.CAMERA_FRAME / "valid-mono8.json").read_text())

    def frame(capture_id: str) -> bytes:
        return envelope(EventType.CAMERA_FRAME, {**example["data"], "capture_id": capture_id})

    broker.inject(frame_topic, frame("retained"), retain=True)
    workers = [bus(broker, f"w{i}") for i in range(2)]
    got: dict[str, list] = {"w0": [], "w1": []}
    for w in workers:
        w.subscribe_event(
            EventType.CAMERA_FRAME, lambda ev, name=w.service: got[name].append(ev.data["capture_id"]), share_group="e"
        )
        w.start()
    assert got == {"w0": [], "w1": []}
    for i in range(4):
        broker.inject(frame_topic, frame(f"f{i}"))
    assert got == {"w0": ["f0", "f2"], "w1": ["f1", "f3"]}


def test_a_handler_that_publishes_queues_behind_the_message_being_delivered():
    broker = FakeBroker()
    a, b = bus(broker, "a"), bus(broker, "b")
    trace: list[str] = []

    def on_a(ev) -> None:
        trace.append(f"a got {ev.data['command_id']}")
        a.publish(EventType.MOTOR_EVENT, {"kind": "accepted", "command_id": ev.data["command_id"]})
        trace.append("a published")

    a.subscribe_event(EventType.MOTOR_CMD, on_a)
    b.subscribe_event(EventType.MOTOR_CMD, lambda ev: trace.append(f"b got {ev.data['command_id']}"))
    b.subscribe_event(EventType.MOTOR_EVENT, lambda ev: trace.append(f"b got event {ev.data['command_id']}"))
    a.start()
    b.start()
    broker.inject("fgc/rig1/motor/cmd", envelope(EventType.MOTOR_CMD, {"command_id": "c1", "action": "stop"}))
    assert trace == ["a got c1", "a published", "b got c1", "b got event c1"]


def test_acks_pubacks_and_publishes_while_down():
    broker = FakeBroker()
    rec = bus(broker, "rec", manual_ack=True)
    held: list = []
    rec.subscribe_raw("fgc/rig1/x/#", held.append)
    rec.start()
    broker.inject("fgc/rig1/x", b"1")
    broker.inject("fgc/rig1/x", b"2", qos=0)
    assert broker.acks == []  # a raw handler with manual_ack acks itself
    rec.ack(held[0])
    rec.ack(held[1])  # QoS 0: nothing to ack
    assert broker.acks == [("fgc-rig1-rec", held[0].mid)]

    pub = bus(broker, "pub")
    pub.start()
    broker.withhold_pubacks = True
    info = pub.publish(EventType.MOTOR_CMD, {"command_id": "c", "action": "stop"}, wait_s=0.01)
    assert not info.is_published()
    broker.withhold_pubacks = False
    broker.go_down()
    assert not pub.connected.is_set()
    info = pub.publish(EventType.MOTOR_CMD, {"command_id": "d", "action": "stop"})
    assert not info.is_published()
    broker.come_up()
    assert pub.connected.is_set() and info.is_published()
    assert broker.sent_by("pub", EventType.MOTOR_CMD)[-1].data["command_id"] == "d"


def test_a_failing_handler_is_reported_and_the_bus_goes_on():
    broker = FakeBroker()
    b = bus(broker)
    calls: list = []

    def handler(event) -> None:
        calls.append(event)
        if len(calls) == 1:
            raise RuntimeError("boom")

    b.subscribe_event(EventType.CONTROL_SET, handler)
    b.start()
    for active in (False, True):
        broker.inject(CONTROL_TOPIC, envelope(EventType.CONTROL_SET, {"active": active}))
    (err,) = broker.sent_by("svc", EventType.ERROR)
    assert err.data["code"] == ErrorCode.HANDLER_EXCEPTION and err.data["message"] == "RuntimeError: boom"
    assert [e.data["active"] for e in calls] == [False, True]


def test_publish_refuses_invalid_data_and_numbers_each_envelope():
    broker = FakeBroker()
    b = bus(broker, "scheduler")
    b.start()
    with pytest.raises(ValueError):
        b.publish(EventType.MOTOR_CMD, {"command_id": "x", "action": "fly"})
    for i in range(5):
        b.publish(EventType.MOTOR_CMD, {"command_id": f"c{i}", "action": "stop"})
    cmds = broker.sent_by("scheduler", EventType.MOTOR_CMD)
    seqs = [m.envelope["sequence"] for m in cmds]
    assert seqs == list(range(seqs[0], seqs[0] + 5)) and len({m.envelope["id"] for m in cmds}) == 5
    assert {(m.topic, m.qos, m.retain) for m in cmds} == {("fgc/rig1/motor/cmd", 1, False)}


def test_a_subscription_added_later_gets_the_topics_already_matched_and_the_memory_is_bounded(monkeypatch):
    # the bus remembers which subscriptions a topic matches (bus_base._matches): a new subscription
    # must clear that, and a flood of distinct topics must not grow it without bound
    import fgc_common.bus_base as bus_base

    broker = FakeBroker()
    rec = bus(broker, "rec", manual_ack=True)
    first: list = []
    later: list = []
    rec.subscribe_raw("fgc/rig1/x/#", lambda m: first.append(m.payload))
    rec.start()
    broker.inject("fgc/rig1/x/a", b"1")
    rec.subscribe_raw("fgc/rig1/+/a", lambda m: later.append(m.payload))
    broker.inject("fgc/rig1/x/a", b"2")
    broker.inject("fgc/rig1/y/a", b"3")
    assert (first, later) == ([b"1", b"2"], [b"2", b"3"])
    monkeypatch.setattr(bus_base, "MATCH_CACHE_TOPICS", 8)
    for i in range(50):
        broker.inject(f"fgc/rig1/x/{i}", b"n")
    assert len(first) == 52 and len(rec._matches) <= 8
