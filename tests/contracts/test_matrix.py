"""The matrix itself: its rows cover exactly what the registry says is consumed and published, the
documented codes are what the shared validator gives, and the contract check catches each breach."""

from __future__ import annotations

import json

import pytest
import yaml

from fgc_common import registry
from fgc_common.envelope import make_envelope
from fgc_common.registry import ErrorCode, EventType
from fgc_common.schemas import InvalidMessage, store
from fgc_contracts import asyncapi
from tests.harness.contract_check import problems

from .matrix import KNOWN_DEVIATIONS, READERS_OF_EVERYTHING, REPO, consume_rows, publications, subscriptions
from .test_consume import CONSUMES
from .test_publish import PRODUCES

T = EventType


def test_every_consumer_in_the_registry_has_its_rows_and_no_row_is_extra():
    assert set(CONSUMES) == subscriptions(), "add the new subscriber to CONSUMES in test_consume.py"


def test_every_publisher_in_the_registry_has_a_scenario_publishing_each_of_its_types():
    rows = {(s, t) for s, types in PRODUCES.items() for t in types}
    assert rows == publications(), "add the new publisher/type to PRODUCES (and its scenario) in test_publish.py"


@pytest.mark.parametrize("pair", sorted(CONSUMES), ids=str)
def test_the_documented_codes_are_the_shared_validators(pair):
    """What the matrix expects on the wire is what fgc_common rejects with (the C++ side has its own
    validator: there the matrix is the cross-check)."""
    service, event_type = pair
    for row in consume_rows(service, event_type):
        if row.case in ("another-type",) or (service, row.case.removesuffix(" (known deviation)")) in KNOWN_DEVIATIONS:
            continue  # subscription-level, or documented as a deviation
        try:
            env = store().parse(row.payload)
        except InvalidMessage as exc:
            assert exc.code == row.expect, row.id
        else:
            assert row.expect is None and env["type"] == event_type, row.id


def test_every_type_has_consumers_or_is_only_recorded():
    # a channel nobody consumes is fine (the recorder keeps it); a consumer that is no service is a typo
    services = {"scheduler", "motor_gateway", "camera_service", "encoder_worker", "operator", "uplink"}
    known = {*services, *READERS_OF_EVERYTHING}
    assert {s for s, _ in subscriptions()} <= known


def test_the_contract_check_catches_each_breach():
    env = make_envelope("fgc/rig1/scheduler", T.MOTOR_CMD, {"command_id": "c", "action": "stop"}, 1)
    good = json.dumps(env).encode()
    assert problems("fgc/rig1/motor/cmd", good, qos=1, retain=False) == []
    assert "belongs on" in problems("fgc/rig1/camera/cmd/trigger", good)[0]
    assert "QoS 0" in problems("fgc/rig1/motor/cmd", good, qos=0)[0]
    assert "retain=True" in problems("fgc/rig1/motor/cmd", good, retain=True)[0]
    assert "never retained" in problems("fgc/rig1/motor/cmd", good, retained_copy=True)[0]
    forged = json.dumps({**env, "source": "fgc/rig1/recorder"}).encode()
    assert "not a publisher" in problems("fgc/rig1/motor/cmd", forged)[0]
    assert "does not validate" in problems("fgc/rig1/motor/cmd", b"{")[0]
    status = make_envelope(
        "fgc/rig1/recorder", T.SERVICE_STATUS, {"service": "recorder", "state": "online", "version": "1"}, 1
    )
    assert (
        "belongs on fgc/rig1/recorder/status" in problems("fgc/rig1/scheduler/status", json.dumps(status).encode())[0]
    )


def test_the_asyncapi_document_lists_each_channels_publishers_and_subscribers():
    doc = yaml.safe_load((REPO / "schemas" / "asyncapi.yaml").read_text())
    for k in registry.EVENTS:
        cid = asyncapi.channel_id(k.type)
        send, receive = doc["operations"][f"send_{cid}"], doc["operations"].get(f"receive_{cid}")
        assert send["x-fgc-publishers"] == list(k.publishers)
        assert receive is not None and receive["x-fgc-subscribers"] == list(k.subscribers), k.type
        assert receive["action"] == "receive" and receive["channel"] == {"$ref": f"#/channels/{cid}"}


def test_error_codes_of_the_matrix_exist():
    assert {ErrorCode.INPUT_TOPIC_MISMATCH, ErrorCode.INPUT_UNEXPECTED_TYPE} <= set(registry.ERRORS)
