"""Every input class the shared parser must refuse, each with its fgc.error code (no exception escapes)."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fgc_common import schemas
from fgc_common.envelope import make_envelope
from fgc_common.registry import ErrorCode
from fgc_common.schemas import MAX_PAYLOAD_BYTES, InvalidMessage, check_channel, ecma_pattern, loads_strict, store

S = store()


def envelope(event_type="fgc.control.set.v1", data=None, **fields) -> dict:
    env = make_envelope("fgc/rig1/test", event_type, data if data is not None else {"active": True}, 1)
    env.update(fields)
    return env


def raw(env) -> bytes:
    return json.dumps(env).encode()


def code_of(payload: bytes) -> str:
    with pytest.raises(InvalidMessage) as info:
        S.parse(payload)
    return info.value.code


def test_a_valid_envelope_passes():
    assert S.parse(raw(envelope()))["data"] == {"active": True}


@pytest.mark.parametrize("depth", [33, 1000, 20_000])
def test_deep_nesting_is_refused_before_json_recurses(depth):
    assert code_of(b"[" * depth + b"]" * depth) == ErrorCode.INPUT_TOO_DEEP
    inner = b'{"a":' * depth + b"1" + b"}" * depth
    fits = len(inner) <= MAX_PAYLOAD_BYTES
    assert code_of(inner) == (ErrorCode.INPUT_TOO_DEEP if fits else ErrorCode.INPUT_TOO_LARGE)
    with pytest.raises(InvalidMessage) as info:
        loads_strict(inner)  # the size limit aside, the depth check alone holds too
    assert info.value.code == ErrorCode.INPUT_TOO_DEEP


def test_brackets_inside_strings_do_not_count_as_nesting():
    env = envelope(data={"active": True, "correlation_id": "[[[[" * 10})
    env["note"] = '\\"[{' * 100
    assert S.parse(raw(env))["data"]["active"] is True


def test_size_at_the_limit_is_read_and_over_it_refused():
    env = envelope()
    filler = MAX_PAYLOAD_BYTES - len(raw(envelope(pad="")))
    at = raw(envelope(pad="x" * filler))
    assert len(at) == MAX_PAYLOAD_BYTES
    assert S.parse(at)["pad"]
    assert code_of(raw(envelope(pad="x" * (filler + 1)))) == ErrorCode.INPUT_TOO_LARGE
    assert env


@pytest.mark.parametrize(
    "payload",
    [b"\xff\xfe{\x00}\x00", b'{"a": "\xc3\x28"}', b"\xed\xa0\x80", '{"a": "é"}'.encode("utf-16")],
)
def test_non_utf8_is_refused(payload):
    assert code_of(payload) == ErrorCode.INPUT_NOT_UTF8


def test_a_lone_surrogate_escape_is_refused_and_a_pair_is_read():
    env = envelope(data={"active": True, "correlation_id": "x"})
    text = raw(env).decode().replace('"x"', '"\\ud800"')
    assert code_of(text.encode()) == ErrorCode.INPUT_NOT_UTF8
    assert S.parse(raw(envelope(data={"active": True, "correlation_id": "\U0001f600"})))


def test_duplicate_keys_are_refused():
    text = raw(envelope()).decode().replace('"active": true', '"active": true, "active": false')
    assert code_of(text.encode()) == ErrorCode.INPUT_DUPLICATE_KEY


@pytest.mark.parametrize("time", ["2026-13-01T00:00:00.000Z", "0000-01-01T00:00:00.000Z", "2026-02-30T12:00:00.000Z"])
def test_times_of_the_right_shape_that_are_no_instant(time):
    assert code_of(raw(envelope(time=time))) == ErrorCode.INPUT_INVALID_TIME


def test_a_trailing_newline_fails_the_pattern_as_in_ecmascript():
    assert code_of(raw(envelope(time="2026-12-13T02:45:40.123Z\n"))) == ErrorCode.INPUT_INVALID_ENVELOPE
    trigger = {"capture_id": "c1", "unix_ms": 1, "yaw_deg": 0.0, "pitch_deg": 0.0, "labels": ["cam0\n"]}
    assert code_of(raw(envelope("fgc.camera.trigger.v1", trigger))) == ErrorCode.INPUT_INVALID_DATA
    assert ecma_pattern("^[a-z0-9]+$").search("cam0\n") is None
    assert ecma_pattern("^[a-z0-9]+$").search("cam0")
    assert ecma_pattern("^[$]x$").search("$x")  # a $ inside a class is a literal
    assert ecma_pattern(r"^a\$$").search("a$")


@pytest.mark.parametrize(
    "field,value",
    [("sequence", 2**63), ("sequence", 2**64), ("sequence", -(2**63) - 1), ("sequence", 10**400)],
)
def test_integers_beyond_64_bits(field, value):
    text = raw(envelope()).decode().replace('"sequence": 1', f'"{field}": {value}')
    assert code_of(text.encode()) == ErrorCode.INPUT_NUMBER_OUT_OF_RANGE


def test_huge_numbers_in_data():
    cmd = raw(envelope("fgc.motor.cmd.v1", {"command_id": "m1", "action": "move", "yaw_deg": 1, "pitch_deg": 0}))
    assert code_of(cmd.replace(b'"yaw_deg": 1', b'"yaw_deg": ' + b"9" * 30)) == ErrorCode.INPUT_NUMBER_OUT_OF_RANGE
    assert code_of(cmd.replace(b'"yaw_deg": 1', b'"yaw_deg": 1e999')) == ErrorCode.INPUT_NUMBER_OUT_OF_RANGE
    # inside int64 it parses; the consumer's own range check answers it (tests/motor_gateway)
    assert S.parse(cmd.replace(b'"yaw_deg": 1', b'"yaw_deg": 9223372036854775807'))


@pytest.mark.parametrize("word", [b"NaN", b"Infinity", b"-Infinity"])
def test_nan_and_infinity(word):
    cmd = raw(envelope("fgc.motor.cmd.v1", {"command_id": "m1", "action": "move", "yaw_deg": 1, "pitch_deg": 0}))
    assert code_of(cmd.replace(b'"yaw_deg": 1', b'"yaw_deg": ' + word)) == ErrorCode.INPUT_MALFORMED_JSON


def test_unknown_type():
    env = envelope()
    env["type"] = env["dataschema"] = "fgc.nothing.here.v1"
    env["dataschema"] = "urn:fgc:schema:fgc.nothing.here.v1"
    assert code_of(raw(env)) == ErrorCode.INPUT_UNKNOWN_TYPE


def test_wrong_topic_contradicting_topic_and_retained_copy():
    cmd = envelope("fgc.motor.cmd.v1", {"command_id": "m1", "action": "stop"})
    with pytest.raises(InvalidMessage) as info:
        check_channel(cmd, "fgc/rig1/camera/cmd/trigger", False, "rig1")
    assert info.value.code == ErrorCode.INPUT_TOPIC_MISMATCH
    with pytest.raises(InvalidMessage) as info:
        check_channel(cmd, "fgc/rig2/motor/cmd", False, "rig1")
    assert info.value.code == ErrorCode.INPUT_TOPIC_MISMATCH
    with pytest.raises(InvalidMessage) as info:
        check_channel(cmd, "fgc/rig1/motor/cmd", True, "rig1")
    assert info.value.code == ErrorCode.INPUT_RETAINED
    check_channel(cmd, "fgc/rig1/motor/cmd", False, "rig1")
    status = envelope("fgc.camera.status.v1", {"label": "cam0", "online": True})
    check_channel(status, "fgc/rig1/camera/cam0/status", True, "rig1")  # a retained type may be retained
    with pytest.raises(InvalidMessage) as info:
        check_channel(status, "fgc/rig1/camera/cam1/status", True, "rig1")
    assert info.value.code == ErrorCode.INPUT_TOPIC_MISMATCH


def test_loads_strict_is_a_value_error_for_old_callers():
    with pytest.raises(ValueError):
        loads_strict(b"[" * 50_000)


number_literals = st.one_of(
    st.integers(min_value=-(10**25), max_value=10**25).map(str),
    st.sampled_from(["9223372036854775807", "-9223372036854775808", "9223372036854775808", "1e308", "1.8e308"]),
    st.sampled_from(["1e999", "-1E400", "1e+400", "1e-400", "4.9e-324", "123456789012345678.5e99", "0.0", "-0"]),
    st.builds(
        lambda m, f, e: f"{m}.{f}e{e}",
        st.integers(-(10**20), 10**20),
        st.integers(0, 10**6),
        st.integers(-400, 400),
    ),
)


@settings(max_examples=500, deadline=None)
@given(literals=st.lists(number_literals, min_size=1, max_size=6))
def test_the_fast_number_path_refuses_and_accepts_what_the_checked_path_does(literals):
    """loads_strict skips its per-number hooks when no literal can overflow: the verdict must not change."""
    text = '{"n": [' + ", ".join(literals) + '], "s": "' + "".join(literals)[:40] + '"}'
    try:
        checked = ("ok", schemas.loads_strict(text.encode(), checked_numbers=True))
    except InvalidMessage as exc:
        checked = ("refused", exc.code)
    try:
        fast = ("ok", loads_strict(text.encode()))
    except InvalidMessage as exc:
        fast = ("refused", exc.code)
    assert fast == checked
