"""The scheduler's shell on the FakeBus: message in -> exact publishes out, in order, error replies
included. No worker thread (threaded=False) and a clock the test moves, so nothing waits or sleeps."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest

from fgc_common.envelope import make_envelope
from fgc_common.registry import ErrorCode, EventType
from fgc_testing.fakebus import FakeBroker, FakeBus
from scheduler.config import SchedulerSettings
from scheduler.service import SchedulerService, build
from tests.harness.fakes import Clock, client, service_config

T = EventType
SRC = "fgc/rig1/scheduler"
FAST = {
    "interval_s": 2.0,
    "settle_ms": 0,
    "restore_wait_s": 0.5,
    "move_timeout_s": 20.0,
    "trigger_timeout_s": 5.0,
    "grid": {"yaw_deg": [0.0, 10.0, 20.0], "pitch_deg": [0.0]},
}
EXAMPLES = Path(__file__).resolve().parents[2] / "schemas" / "examples"


def axis(deg: float, still: bool) -> dict:
    return {
        "state": "idle" if still else "moving",
        "counts": round(deg * 100),
        "degrees": deg,
        "flags": 0,
        "standstill": still,
        "fault": False,
    }


class Rig:
    """The scheduler shell and the clients around it on one fake broker."""

    def __init__(self, broker: FakeBroker, **settings):
        self.broker = broker
        self.clock = Clock()
        ids = itertools.count(1)
        self.svc = SchedulerService(
            service_config("scheduler", SchedulerSettings(**{**FAST, **settings})),
            bus=FakeBus(broker, "rig1", "scheduler"),
            clock=self.clock,
            wall_ms=lambda: int(self.clock.t * 1000),
            threaded=False,
            new_id=lambda: f"id-{next(ids)}",
        )
        self.gateway = client(broker, "motor_gateway")
        self.cameras = client(broker, "camera_service")
        self.operator = client(broker, "operator")
        self._seen = 0

    def start(self) -> None:
        self.svc.start()

    def boot(self) -> None:
        """Start; no retained state, so the config is used once restore_wait_s has passed."""
        self.start()
        self.clock.advance(FAST["restore_wait_s"])
        self.svc.fire_due()

    def advance(self, dt: float) -> None:
        self.clock.advance(dt)
        self.svc.fire_due()

    def new(self) -> list:
        """What the scheduler published since the last call, in order."""
        sent = self.broker.sent_by("scheduler")
        out, self._seen = sent[self._seen :], len(sent)
        return out

    def telemetry(self, yaw: float, still: bool = True, pitch: float = 0.0) -> None:
        self.gateway.publish(
            T.MOTOR_TELEMETRY, {"yaw": axis(yaw, still), "pitch": axis(pitch, still), "received_unix_ms": 1}
        )


def publish(bus: FakeBus, event_type: str, data: dict, **params: str) -> dict:
    """Publish and return the envelope that went out (for its id)."""
    before = len(bus.fake_broker.sent)
    bus.publish(event_type, data, **params)
    return bus.fake_broker.sent[before].envelope


def state(**fields) -> dict:
    """The state data the scheduler publishes for the FAST config, with `fields` changed."""
    base = {
        "control_code": 0,
        "active": True,
        "phase": "idle",
        "grid_index": 0,
        "grid_direction": 1,
        "grid_size": 3,
        "grid": [[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]],
        "move_timeout_s": FAST["move_timeout_s"],
        "trigger_timeout_s": FAST["trigger_timeout_s"],
        "target_hdg": 0.0,
        "interval_s": FAST["interval_s"],
        "target": None,
        "last_capture": None,
        "captures_total": 0,
        "last_error": None,
        "hold": None,  # why capture is held (phase "held"), else None
    }
    return {**base, **fields}


@pytest.fixture
def rig(fake_broker):
    r = Rig(fake_broker)
    yield r
    r.svc.stop()


def types(sent) -> list[str]:
    return [m.type for m in sent]


def test_boot_waits_for_the_retained_state_then_runs_move_settle_trigger_advance(fake_broker):
    rig = Rig(fake_broker)
    rig.start()
    assert [(m.type, m.data["state"], m.retain) for m in rig.new()] == [(T.SERVICE_STATUS, "online", True)]
    rig.advance(0.4)
    assert rig.new() == []  # still waiting for a retained state
    rig.advance(0.1)
    assert [(m.type, m.data, m.retain) for m in rig.new()] == [(T.SCHEDULER_STATE, state(), True)]

    rig.telemetry(5.0, still=False)
    cmd, st = rig.new()
    assert (cmd.type, cmd.data, cmd.qos, cmd.retain) == (
        T.MOTOR_CMD,
        {"command_id": "id-1", "action": "move", "yaw_deg": 0.0, "pitch_deg": 0.0},
        1,
        False,
    )
    target = {"yaw_deg": 0.0, "pitch_deg": 0.0, "command_id": "id-1"}
    assert (st.type, st.data) == (T.SCHEDULER_STATE, state(phase="moving", target=target))

    rig.telemetry(0.01)  # still, within tolerance, settle_ms 0: trigger; no camera online: taken at once
    trig, st = rig.new()
    taken_ms = int(rig.clock.t * 1000)
    assert (trig.type, trig.data) == (
        T.CAMERA_TRIGGER,
        {
            "capture_id": "id-2",
            "unix_ms": taken_ms,
            "yaw_deg": 0.01,
            "pitch_deg": 0.0,
            "yaw_counts": 1,
            "pitch_counts": 0,
            "grid_index": 0,
        },
    )
    last = {"capture_id": "id-2", "unix_ms": taken_ms, "yaw_deg": 0.01, "pitch_deg": 0.0}
    assert st.data == state(grid_index=1, last_capture=last, captures_total=1)

    rig.advance(1.9)
    assert rig.new() == []  # the interval has not passed
    rig.advance(0.1)
    assert [(m.type, m.data.get("yaw_deg"), m.data.get("phase")) for m in rig.new()] == [
        (T.MOTOR_CMD, 10.0, None),
        (T.SCHEDULER_STATE, None, "moving"),
    ]
    rig.svc.stop()
    assert [(m.type, m.data["state"]) for m in rig.new()] == [(T.SERVICE_STATUS, "offline")]


def test_control_requests_are_answered_and_every_bad_input_gets_its_exact_replies(fake_broker):
    rig = Rig(fake_broker, active=False)
    rig.boot()
    rig.new()
    topic = "fgc/rig1/control/set"
    ok = publish(rig.operator, T.CONTROL_SET, {"interval_s": 5.0, "correlation_id": "op-1"})
    res, st = rig.new()
    assert res.data == {
        "correlation_id": "op-1",
        "request_id": ok["id"],
        "accepted": True,
        "applied": {"interval_s": 5.0},
    }
    assert st.data == state(active=False, interval_s=5.0)

    def replies_to(payload: bytes) -> list[tuple]:
        fake_broker.inject(topic, payload)
        return [(m.type, m.data.get("code") or m.data.get("correlation_id"), m.data.get("accepted")) for m in rig.new()]

    def env(data: dict, event_type: str = T.CONTROL_SET) -> tuple[bytes, dict]:
        e = make_envelope("fgc/rig1/operator", event_type, data, 7)
        return json.dumps(e).encode(), e

    assert replies_to(b"{not json") == [(T.ERROR, ErrorCode.INPUT_MALFORMED_JSON, None)]
    assert replies_to(b'{"specversion": "1.0", "data": {"target_hdg": NaN}}') == [
        (T.ERROR, ErrorCode.INPUT_MALFORMED_JSON, None)
    ]
    assert replies_to(b"x" * (64 * 1024 + 1)) == [(T.ERROR, ErrorCode.INPUT_TOO_LARGE, None)]
    bad_code, _ = env({"control_code": 5, "correlation_id": "op-2"})
    assert replies_to(bad_code) == [
        (T.ERROR, ErrorCode.INPUT_INVALID_DATA, None),
        (T.CONTROL_RESULT, "op-2", False),  # invalid, but correlatable: answered too (on_invalid)
    ]
    bad_hdg, bad_hdg_env = env({"control_code": 1, "target_hdg": 400.0})
    assert replies_to(bad_hdg) == [
        (T.ERROR, ErrorCode.INPUT_INVALID_DATA, None),
        (T.CONTROL_RESULT, bad_hdg_env["id"], False),  # no correlation id: the envelope id
    ]
    wrong_type, _ = env({"command_id": "c1", "action": "stop"}, T.MOTOR_CMD)
    assert replies_to(wrong_type) == [(T.ERROR, ErrorCode.INPUT_UNEXPECTED_TYPE, None)]  # not a request
    empty, _ = env({"correlation_id": "op-4"})
    assert replies_to(empty) == [(T.CONTROL_RESULT, "op-4", False)]  # schema-valid, semantically empty
    errors = fake_broker.sent_by("scheduler", T.ERROR)
    assert all(e.data["topic"] == topic and e.data["service"] == "scheduler" for e in errors)
    assert "control_code" in errors[3].data["message"] and "target_hdg" in errors[4].data["message"]
    results = fake_broker.sent_by("scheduler", T.CONTROL_RESULT)
    assert "empty request" in results[-1].data["reason"] and "see the fgc.error" in results[1].data["reason"]

    publish(rig.operator, T.CONTROL_SET, {"active": True, "correlation_id": "op-5"})
    assert types(rig.new())[:2] == [T.CONTROL_RESULT, T.SCHEDULER_STATE]  # only a good request changes state


def test_a_request_during_boot_is_answered_after_the_restore_and_wins_over_it(fake_broker):
    rig = Rig(fake_broker)
    rig.start()
    rig.new()
    publish(rig.operator, T.CONTROL_SET, {"interval_s": 9.0, "correlation_id": "early"})
    assert rig.new() == []
    rig.advance(0.5)
    res, st = rig.new()
    assert (res.data["correlation_id"], res.data["accepted"], st.data["interval_s"]) == ("early", True, 9.0)


def test_restore_takes_only_our_own_retained_state(fake_broker):
    retained = json.loads((EXAMPLES / T.SCHEDULER_STATE / "valid-paused.json").read_text())
    data = {**retained["data"], "grid_index": 2, "grid_size": 3, "interval_s": 7.0}
    ours = make_envelope(SRC, T.SCHEDULER_STATE, data, 41)
    fake_broker.inject("fgc/rig1/scheduler/state", json.dumps(ours), retain=True)
    rig = Rig(fake_broker)
    rig.start()
    status, st = rig.new()  # no restore wait: the retained state came with the subscription
    assert status.type == T.SERVICE_STATUS
    assert (st.data["grid_index"], st.data["interval_s"], st.data["active"]) == (2, 7.0, data["active"])
    # a live copy on the topic (here from someone else) is not a restore and not an error
    fake_broker.inject("fgc/rig1/scheduler/state", b"{live garbage")
    assert rig.new() == []


def test_the_topic_not_the_source_string_proves_a_retained_state_and_a_corrupt_one_is_an_error(fake_broker):
    # only the scheduler's user may write the state topic (the ACL), so the envelope's `source`, which anyone
    # could have written, is not what the restore trusts: a state whose source says otherwise is restored
    other = make_envelope("fgc/rig1/intruder", T.SCHEDULER_STATE, state(grid_index=2), 3)
    fake_broker.inject("fgc/rig1/scheduler/state", json.dumps(other), retain=True)
    rig = Rig(fake_broker)
    rig.start()
    status, st = rig.new()
    assert status.type == T.SERVICE_STATUS
    assert st.data["grid_index"] == 2
    rig.svc.stop()

    corrupt = make_envelope(SRC, T.SCHEDULER_STATE, {"phase": "nonsense"}, 1)
    broker2 = FakeBroker()
    broker2.inject("fgc/rig1/scheduler/state", json.dumps(corrupt), retain=True)
    rig2 = Rig(broker2)
    rig2.start()
    status, err = rig2.new()
    assert status.type == T.SERVICE_STATUS
    assert (err.data["code"], err.data["topic"]) == (ErrorCode.INPUT_INVALID_DATA, "fgc/rig1/scheduler/state")
    rig2.advance(0.5)
    assert [(m.type, m.data["grid_index"]) for m in rig2.new()] == [(T.SCHEDULER_STATE, 0)]
    rig2.svc.stop()


def test_a_capture_waits_for_every_online_camera_and_times_out_naming_the_missing(fake_broker):
    for label in ("cam0", "cam1"):
        publish(client(fake_broker, "camera_service"), T.CAMERA_STATUS, {"label": label, "online": True}, label=label)
    rig = Rig(fake_broker)
    rig.boot()
    rig.telemetry(0.0)
    rig.telemetry(0.0)
    trig = [m for m in rig.new() if m.type == T.CAMERA_TRIGGER][0].data
    frame = json.loads((EXAMPLES / T.CAMERA_FRAME / "valid-mono8.json").read_text())["data"]
    rig.cameras.publish(T.CAMERA_FRAME, {**frame, "capture_id": trig["capture_id"], "label": "cam0"}, label="cam0")
    assert rig.new() == []  # still waiting for cam1
    rig.advance(4.9)
    assert rig.new() == []
    rig.advance(0.1)
    err, st = rig.new()
    assert (err.data["code"], err.data["capture_id"]) == (ErrorCode.SCHEDULER_TRIGGER_TIMEOUT, trig["capture_id"])
    assert "cam1" in err.data["message"] and "cam0" not in err.data["message"]
    assert (st.data["grid_index"], st.data["last_error"].split(":")[0]) == (1, ErrorCode.SCHEDULER_TRIGGER_TIMEOUT)


def test_the_camera_services_last_will_releases_a_waiting_capture(fake_broker):
    cameras = FakeBus(fake_broker, "rig1", "camera_service")
    cameras.start()
    publish(cameras, T.CAMERA_STATUS, {"label": "cam0", "online": True}, label="cam0")
    rig = Rig(fake_broker, trigger_timeout_s=60.0)
    rig.boot()
    rig.telemetry(0.0)
    rig.telemetry(0.0)
    trig = [m for m in rig.new() if m.type == T.CAMERA_TRIGGER][0].data
    cameras.lose_connection()  # the broker publishes its will: every camera it announced is gone
    held, err, st = rig.new()
    assert (held.data["code"], held.data["message"]) == (
        ErrorCode.SCHEDULER_HELD,
        "capture held: no camera online; it resumes by itself when that clears",
    )
    assert (err.data["code"], err.data["capture_id"]) == (ErrorCode.SCHEDULER_CAMERA_LOST, trig["capture_id"])
    # the capture is released and the next waypoint waits: with no camera online there is nothing to trigger
    assert (st.data["phase"], st.data["grid_index"], st.data["hold"]) == ("held", 1, ["no camera online"])


def test_move_timeout_then_a_rejected_move_skip_their_waypoints(fake_broker):
    rig = Rig(fake_broker, move_timeout_s=1.0)
    rig.boot()
    rig.new()
    rig.telemetry(5.0, still=False)
    first = rig.new()[0].data
    rig.advance(1.0)
    err, stop, st = rig.new()
    assert err.data["code"] == ErrorCode.SCHEDULER_MOVE_TIMEOUT and first["command_id"] in err.data["message"]
    assert stop.data == {"command_id": "id-2", "action": "stop"}
    assert (st.data["phase"], st.data["grid_index"]) == ("idle", 1)  # waypoint 0 skipped
    rig.clock.advance(2.0)
    rig.telemetry(5.0, still=False)
    second, _ = rig.new()
    assert (second.data["action"], second.data["yaw_deg"]) == ("move", 10.0)
    rig.gateway.publish(
        T.MOTOR_EVENT, {"kind": "rejected", "command_id": second.data["command_id"], "reason": "pitch outside limits"}
    )
    err, st = rig.new()
    assert err.data["code"] == ErrorCode.SCHEDULER_MOVE_REJECTED and "pitch outside limits" in err.data["message"]
    assert (st.data["phase"], st.data["grid_index"]) == ("idle", 2)


def test_bad_input_on_every_other_topic_is_one_error_each_and_changes_nothing(fake_broker):
    rig = Rig(fake_broker)
    rig.boot()
    rig.new()
    cases = [
        (
            "fgc/rig1/motor/telemetry",
            make_envelope("fgc/rig1/motor_gateway", T.MOTOR_TELEMETRY, {"received_unix_ms": 1}, 1),
        ),
        ("fgc/rig1/motor/event", b'{"kind": "accepted"'),
        (
            "fgc/rig1/camera/cam0/frame",
            make_envelope("fgc/rig1/camera_service", T.CAMERA_FRAME, {"capture_id": "bad id!"}, 2),
        ),
        (
            "fgc/rig1/camera/cam0/status",
            make_envelope("fgc/rig1/camera_service", T.CAMERA_STATUS, {"label": "cam0", "online": "yes"}, 3),
        ),
        ("fgc/rig1/camera_service/status", b"\xff\xfe"),
    ]
    for topic, payload in cases:
        fake_broker.inject(topic, payload if isinstance(payload, bytes) else json.dumps(payload))
        out = rig.new()
        assert [(m.type, m.data["topic"]) for m in out] == [(T.ERROR, topic)], topic
    assert [m.data["code"] for m in fake_broker.sent_by("scheduler", T.ERROR)] == [
        ErrorCode.INPUT_INVALID_DATA,
        ErrorCode.INPUT_MALFORMED_JSON,
        ErrorCode.INPUT_INVALID_DATA,
        ErrorCode.INPUT_INVALID_DATA,
        ErrorCode.INPUT_NOT_UTF8,
    ]


def test_a_retained_control_request_is_never_applied_and_gets_no_answer(fake_broker):
    # an operator published a pause with -r: it must not pause a scheduler that (re)connects later
    stale = make_envelope("fgc/rig1/operator", T.CONTROL_SET, {"active": False, "correlation_id": "stale-1"}, 1)
    fake_broker.inject("fgc/rig1/control/set", json.dumps(stale), retain=True)
    rig = Rig(fake_broker)
    rig.start()
    status, err = rig.new()  # an error, and no fgc.control.result: a stale copy was answered when it was live
    assert status.type == T.SERVICE_STATUS
    assert (err.data["code"], err.data["topic"]) == (ErrorCode.INPUT_RETAINED, "fgc/rig1/control/set")
    rig.advance(0.5)
    assert [(m.type, m.data) for m in rig.new()] == [(T.SCHEDULER_STATE, state())]  # still active
    rig.telemetry(5.0, still=False)
    assert types(rig.new()) == [T.MOTOR_CMD, T.SCHEDULER_STATE]  # and it moves


def test_a_camera_reporting_a_full_spool_holds_capture_until_it_clears(fake_broker):
    cameras = client(fake_broker, "camera_service")
    publish(cameras, T.CAMERA_STATUS, {"label": "cam0", "online": True, "spool_full": True}, label="cam0")
    rig = Rig(fake_broker)
    rig.boot()
    message = "capture held: cam0: spool full; it resumes by itself when that clears"
    status, err, st = rig.new()
    assert status.type == T.SERVICE_STATUS
    assert (err.data["code"], err.data["message"]) == (ErrorCode.SCHEDULER_HELD, message)
    held = state(phase="held", hold=["cam0: spool full"], last_error=f"{ErrorCode.SCHEDULER_HELD}: {message}")
    assert (st.type, st.data) == (T.SCHEDULER_STATE, held)
    rig.telemetry(5.0, still=False)
    rig.advance(10.0)
    rig.telemetry(5.0)
    assert rig.new() == []  # no move, no trigger while held
    publish(cameras, T.CAMERA_STATUS, {"label": "cam0", "online": True, "spool_full": False}, label="cam0")
    cmd, st = rig.new()  # resumes by itself
    assert (cmd.type, cmd.data["action"], cmd.data["yaw_deg"]) == (T.MOTOR_CMD, "move", 0.0)
    assert (st.data["phase"], st.data["hold"]) == ("moving", None)


def test_a_core_failure_is_reported_and_the_shell_goes_on(fake_broker, monkeypatch):
    rig = Rig(fake_broker)
    rig.boot()
    rig.new()
    real = rig.svc.core.handle

    def broken(item, now, unix_ms):
        if type(item).__name__ == "Telemetry":
            raise ZeroDivisionError("boom")
        return real(item, now, unix_ms)

    monkeypatch.setattr(rig.svc.core, "handle", broken)
    rig.telemetry(0.0)
    (err,) = rig.new()
    assert (err.data["code"], err.data["message"]) == (ErrorCode.SCHEDULER_INTERNAL, "ZeroDivisionError: boom")
    publish(rig.operator, T.CONTROL_SET, {"active": False})
    assert types(rig.new())[0] == T.CONTROL_RESULT


def test_build_takes_the_bus_it_is_given(fake_broker):
    bus = FakeBus(fake_broker, "rig1", "scheduler")
    svc = build(service_config("scheduler", SchedulerSettings(**FAST)), bus=bus)
    assert svc.bus is bus


def test_a_control_request_that_arrives_after_its_expiry_is_refused_not_run(fake_broker):
    # a site operator's request, held by a bridge that was down: its envelope time is past the expiry
    rig = Rig(fake_broker, active=True)
    rig.boot()
    rig.new()
    wall = int(rig.clock.t * 1000)
    late = make_envelope("fgc/rig1/operator", T.CONTROL_SET, {"active": False, "correlation_id": "late-1"}, 1,
                         time_ms=wall - 61_000)  # fmt: skip
    fake_broker.inject("fgc/rig1/control/set", json.dumps(late))
    err, res = rig.new()
    assert err.data["code"] == ErrorCode.INPUT_EXPIRED
    assert (res.data["correlation_id"], res.data["accepted"]) == ("late-1", False)
    fresh = make_envelope("fgc/rig1/operator", T.CONTROL_SET, {"uplink_active": False, "correlation_id": "u-1"}, 2,
                          time_ms=wall)  # fmt: skip
    fake_broker.inject("fgc/rig1/control/set", json.dumps(fresh))
    assert rig.new() == []  # the uplink's request: the uplink answers it, the scheduler stays out
