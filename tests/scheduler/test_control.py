"""Control requests: every accepted and rejected case answered, a rejected one changes nothing."""

from __future__ import annotations

import pytest

from scheduler.control import heading_to_yaw, wrap180
from scheduler.messages import ControlRequest

from .harness import Harness, kinds, pubs, tel

RESULT = "fgc.control.result.v1"


def running(**cfg) -> Harness:
    h = Harness(**cfg)
    h.boot(telemetry=tel(0.0))
    return h


@pytest.mark.parametrize(
    "data,applied",
    [
        ({"control_code": 0}, {"control_code": 0}),
        ({"control_code": 1}, {"control_code": 1}),  # the configured target_hdg is known
        ({"control_code": 1, "target_hdg": 359.5}, {"control_code": 1, "target_hdg": 359.5}),
        ({"target_hdg": 0}, {"target_hdg": 0.0}),
        ({"active": False}, {"active": False}),
        ({"interval_s": 86400}, {"interval_s": 86400.0}),
        ({"interval_s": 0.01, "active": True, "unknown_field": 3}, {"interval_s": 0.01, "active": True}),
    ],
)
def test_accepted_requests_echo_what_was_applied(data, applied):
    h = running()
    out = h.feed(ControlRequest("env-1", {**data, "correlation_id": "corr-1"}))
    res = pubs(out, RESULT)
    assert res == [{"correlation_id": "corr-1", "request_id": "env-1", "accepted": True, "applied": applied}]


def test_without_correlation_id_the_envelope_id_is_echoed():
    h = running()
    res = pubs(h.feed(ControlRequest("env-42", {"active": True})), RESULT)[0]
    assert res["correlation_id"] == "env-42" and res["request_id"] == "env-42"


@pytest.mark.parametrize(
    "data,reason",
    [
        ({}, "empty request"),
        ({"correlation_id": "only-this"}, "empty request"),
        ({"contol_code": 1}, "unknown fields: contol_code"),
        ({"control_code": 2}, "unknown control code 2"),
        ({"control_code": True}, "unknown control code True"),
        ({"control_code": "1"}, "unknown control code '1'"),
        ({"target_hdg": 360.0}, "out of range"),
        ({"target_hdg": -0.5}, "out of range"),
        ({"target_hdg": float("nan")}, "out of range"),
        ({"target_hdg": float("inf")}, "out of range"),
        ({"target_hdg": "north"}, "out of range"),
        ({"active": "yes"}, "active must be true or false"),
        ({"interval_s": 0}, "interval_s 0 out of range"),
        ({"interval_s": -1.0}, "out of range"),
        ({"interval_s": 86401}, "out of range"),
        ({"interval_s": 5, "control_code": 7}, "unknown control code 7"),  # one bad field rejects all
    ],
)
def test_rejected_requests_give_the_reason_and_change_nothing(data, reason):
    h = running()
    before = h.core.state()
    out = h.feed(
        ControlRequest("env-9", {**data, "correlation_id": "c9"})
        if "correlation_id" not in data
        else ControlRequest("env-9", data)
    )
    assert kinds(out) == ["result:rejected"]  # no state publish, no motor command
    res = pubs(out, RESULT)[0]
    assert res["accepted"] is False and reason in res["reason"]
    assert res["correlation_id"] in ("c9", "only-this") and res["request_id"] == "env-9"
    assert h.core.state() == before


def test_non_object_data_is_rejected():
    h = running()
    assert kinds(h.feed(ControlRequest("e", ["control_code", 1]))) == ["result:rejected"]  # type: ignore[arg-type]


def test_a_heading_outside_the_yaw_limits_is_rejected():
    h = running(yaw_limits_deg=(-90.0, 90.0))
    res = pubs(h.feed(ControlRequest("e", {"control_code": 1, "target_hdg": 180.0})), RESULT)[0]
    assert not res["accepted"] and "outside the yaw limits [-90.0, 90.0]" in res["reason"]
    assert h.core.control_code == 0
    out = h.feed(ControlRequest("e2", {"control_code": 1, "target_hdg": 270.0}))  # = -90, reachable
    assert pubs(out, RESULT)[0]["accepted"]
    assert pubs(out, "fgc.motor.cmd.v1")[0]["yaw_deg"] == -90.0


def test_code_1_without_any_known_heading_is_rejected():
    h = running(target_hdg=None)
    res = pubs(h.feed(ControlRequest("e", {"control_code": 1})), RESULT)[0]
    assert not res["accepted"] and "needs a target_hdg" in res["reason"]
    # giving the heading in the same request is fine, and afterwards it is known
    assert pubs(h.feed(ControlRequest("e", {"control_code": 1, "target_hdg": 10.0})), RESULT)[0]["accepted"]
    h.feed(ControlRequest("e", {"control_code": 0}))
    assert pubs(h.feed(ControlRequest("e", {"control_code": 1})), RESULT)[0]["accepted"]


def test_a_long_correlation_id_falls_back_to_the_request_id():
    h = running()
    res = pubs(h.feed(ControlRequest("env", {"active": True, "correlation_id": "x" * 65})), RESULT)[0]
    assert res["correlation_id"] == "env"


def test_heading_geometry():
    assert wrap180(359.0 - 1.0) == -2.0 and wrap180(-181.0) == 179.0 and wrap180(180.0) == -180.0
    assert heading_to_yaw(270.0, (-180.0, 180.0)) == -90.0
    assert heading_to_yaw(90.0, (0.0, 720.0), current=400.0) == 450.0
    assert heading_to_yaw(180.0, (-90.0, 90.0)) is None
    assert heading_to_yaw(180.0, (-180.0, 180.0), current=-100.0) == -180.0
