"""Classifying what came off the wire (pure core): valid events become rows, everything else a rejection."""

import json

import pytest

from fgc_common.schemas import store
from recorder.classify import EventRow, Received, RejectedRow, classify, time_ms_of

from .helpers import CMD_TOPIC, TRIGGER_TOPIC, cmd, envelope, raw, trigger


def c(topic: str, payload: bytes, retained: bool = False):
    return classify(Received(topic, payload, retained, 42), store(), "rig1")


def test_valid_event_keeps_raw_bytes_and_indexed_columns():
    env = envelope("fgc.camera.trigger.v1", trigger("cap7"), 9, time_ms=1_700_000_000_123)
    payload = raw(env)
    row = c(TRIGGER_TOPIC, payload)
    assert isinstance(row, EventRow)
    assert (row.id, row.type, row.source, row.sequence) == (env["id"], "fgc.camera.trigger.v1", "fgc/rig1/tester", 9)
    assert row.time_ms == 1_700_000_000_123 and row.received_ms == 42 and not row.retained
    assert row.capture_id == "cap7" and row.payload == payload and row.topic == TRIGGER_TOPIC


def test_a_retained_copy_of_a_command_is_rejected_and_a_retained_status_kept():
    row = c(TRIGGER_TOPIC, raw(envelope("fgc.camera.trigger.v1", trigger("cap8"), 1)), retained=True)
    assert isinstance(row, RejectedRow) and row.code == "input.retained"
    status = envelope("fgc.camera.status.v1", {"label": "cam0", "online": True}, 2)
    row = c("fgc/rig1/camera/cam0/status", raw(status), retained=True)
    assert isinstance(row, EventRow) and row.retained


def test_event_without_capture_id_has_none():
    assert c(CMD_TOPIC, raw(envelope("fgc.motor.cmd.v1", cmd(1), 1))).capture_id is None


@pytest.mark.parametrize(
    "topic,payload,code",
    [
        (CMD_TOPIC, b"{nope", "input.malformed_json"),
        (CMD_TOPIC, b"\xff\xfe", "input.not_utf8"),
        (CMD_TOPIC, b'{"a": NaN}', "input.malformed_json"),
        (CMD_TOPIC, b"[1, 2]", "input.invalid_envelope"),
        (CMD_TOPIC, b'{"specversion": "1.0"}', "input.invalid_envelope"),
        (CMD_TOPIC, raw(envelope("fgc.motor.cmd.v1", {"action": "fly"}, 1)), "input.invalid_data"),
        (CMD_TOPIC, b"x" * (65 * 1024), "input.too_large"),
        (TRIGGER_TOPIC, raw(envelope("fgc.motor.cmd.v1", cmd(1), 1)), "input.topic_mismatch"),
    ],
)
def test_invalid_input_is_rejected_with_the_consumers_code(topic, payload, code):
    row = c(topic, payload)
    assert isinstance(row, RejectedRow)
    assert row.code == code and row.payload == payload and row.owned_topic and row.reason


def test_unknown_type_and_unowned_topic():
    env = envelope("fgc.motor.cmd.v1", cmd(1), 1)
    env["type"] = "fgc.bogus.thing.v1"
    env["dataschema"] = "urn:fgc:schema:fgc.bogus.thing.v1"
    row = c("fgc/rig1/nobody/listens", json.dumps(env).encode())
    assert isinstance(row, RejectedRow) and row.code == "input.unknown_type" and not row.owned_topic


def test_same_bad_message_has_the_same_digest_and_topic_changes_it():
    assert c(CMD_TOPIC, b"x").digest == c(CMD_TOPIC, b"x").digest != c(TRIGGER_TOPIC, b"x").digest


def test_time_parsing():
    assert time_ms_of("1970-01-01T00:00:01.500Z") == 1500
