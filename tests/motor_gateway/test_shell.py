"""motor-gateway's shell on the FakeBus, its serial side on a pty pair the test owns as the firmware:
bus message in -> exact firmware line and exact events out, error replies included; garbage, partial
and overlong lines; a silent firmware. The link thread is the real one, so the test waits on the fake
broker (a condition, no polling) for what that thread publishes."""

from __future__ import annotations

import json
import os
import select
import time
import tomllib
import tty

import pytest

from fgc_common.envelope import make_envelope
from fgc_common.registry import ErrorCode, EventType
from fgc_testing.fakebus import FakeBroker, FakeBus
from motor_gateway.config import MotorGatewaySettings
from motor_gateway.service import MotorGateway, build
from tests.harness.broker import REPO
from tests.harness.fakes import client, service_config
from tests.harness.wait import wait_until

T = EventType
CMD_TOPIC = "fgc/rig1/motor/cmd"
pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def firmware():
    """(master fd, slave path) of a raw pty: the test writes what the firmware would say."""
    master, slave = os.openpty()
    tty.setraw(slave)
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def read_line(fd: int, timeout: float = 5.0) -> bytes:
    """One line the gateway wrote to the firmware (byte by byte, so nothing of the next line is taken)."""
    buf = bytearray()

    def line() -> bytes | None:
        if select.select([fd], [], [], 0.1)[0]:
            buf.extend(os.read(fd, 1))
        return bytes(buf) if buf.endswith(b"\n") else None

    return wait_until(line, timeout, "a line from the gateway", interval=0)


def nothing_written(fd: int) -> bool:
    return not select.select([fd], [], [], 0)[0]


class Gateway:
    def __init__(self, broker: FakeBroker, port: str, **settings):
        with open(REPO / "config" / "sim.toml", "rb") as f:
            table = tomllib.load(f)["motor_gateway"]
        table.update({"port": port, "silence_timeout_s": 0.0, "reply_timeout_s": 30.0, **settings})
        self.broker = broker
        self.gw = MotorGateway(
            service_config("motor_gateway", MotorGatewaySettings(**table)),
            bus=FakeBus(broker, "rig1", "motor_gateway"),
        )
        self.scheduler = client(broker, "scheduler")
        self._seen = 0

    def new(self) -> list:
        sent = self.broker.sent_by("motor_gateway")
        out, self._seen = sent[self._seen :], len(sent)
        return out

    def wait(self, what: str, predicate, timeout: float = 10.0) -> list:
        """Wait until the gateway published something predicate(message) takes; return it with
        everything published before it since the last look."""
        self.broker.wait_for(
            lambda: any(predicate(m) for m in self.broker.sent_by("motor_gateway")[self._seen :]), timeout, what
        )
        out = self.new()
        last = max(i for i, m in enumerate(out) if predicate(m))
        self._seen -= len(out) - last - 1
        return out[: last + 1]

    def wait_event(self, kind: str, **fields) -> list:
        return self.wait(
            f"motor event {kind} {fields}",
            lambda m: (
                m.type == T.MOTOR_EVENT
                and m.data["kind"] == kind
                and all(m.data.get(k) == v for k, v in fields.items())
            ),
        )

    def command(self, command_id: str, action: str, **fields) -> None:
        self.scheduler.publish(T.MOTOR_CMD, {"command_id": command_id, "action": action, **fields})


def kinds(msgs) -> list[str]:
    return [m.data["kind"] if m.type == T.MOTOR_EVENT else m.type for m in msgs]


def test_commands_go_out_as_firmware_lines_and_replies_come_back_as_exact_events(fake_broker, firmware):
    master, path = firmware
    g = Gateway(fake_broker, path)
    g.gw.start()
    try:
        first = g.wait_event("link_up")
        assert [(m.type, m.data.get("state") or m.data.get("kind")) for m in first] == [
            (T.SERVICE_STATUS, "online"),
            (T.MOTOR_EVENT, "link_up"),
        ]
        assert first[1].data == {"kind": "link_up", "port": path}

        os.write(master, b"ST Y:0,100,1 P:0,200,1\r\n")
        (tele,) = g.wait("telemetry", lambda m: m.type == T.MOTOR_TELEMETRY)
        d = tele.data
        assert (d["yaw"]["degrees"], d["yaw"]["counts"], d["pitch"]["degrees"], d["malformed_lines"]) == (
            1.0,
            100,
            2.0,
            0,
        )
        assert (tele.qos, tele.retain) == (0, False)

        g.command("c1", "move", yaw_deg=30.0, pitch_deg=20.0)  # delivered, handled and written before it returns
        assert read_line(master) == b"MOVE 3000,2000\n"
        assert g.new() == []  # accepted only on the firmware's OK
        os.write(master, b"OK MOVE\n")
        (ok,) = g.wait_event("accepted", command_id="c1")
        assert ok.data == {
            "kind": "accepted",
            "command_id": "c1",
            "action": "move",
            "target_counts": {"yaw": 3000, "pitch": 2000},
        }

        g.command("c2", "move", yaw_deg=0.0, pitch_deg=95.0)  # outside the pitch limits: refused at once
        (no,) = g.new()
        assert (no.data["kind"], no.data["command_id"]) == ("rejected", "c2") and "outside limits" in no.data["reason"]
        assert nothing_written(master)

        g.command("c3", "home")
        assert read_line(master) == b"HOME\n"
        os.write(master, b"ERR HOME busy right now\n")
        (err,) = g.wait_event("rejected", command_id="c3")
        assert err.data["reason"] == "firmware: busy right now"
    finally:
        g.gw.stop()
    assert [(m.type, m.data.get("kind") or m.data.get("state")) for m in g.new()] == [
        (T.MOTOR_EVENT, "link_down"),
        (T.SERVICE_STATUS, "offline"),
    ]


def test_bad_bus_input_gets_one_exact_error_each_and_nothing_reaches_the_firmware(fake_broker, firmware):
    master, path = firmware
    g = Gateway(fake_broker, path)
    g.gw.start()
    try:
        g.wait_event("link_up")

        def env(data: dict, event_type: str = T.MOTOR_CMD) -> str:
            return json.dumps(make_envelope("fgc/rig1/scheduler", event_type, data, 1))

        axis = {"state": "idle", "counts": 0, "degrees": 0.0, "flags": 1, "standstill": True, "fault": False}
        nan = env({"command_id": "e", "action": "move", "yaw_deg": 1.0, "pitch_deg": 1}).replace("1.0", "NaN")
        cases = [
            (b"{not json", ErrorCode.INPUT_MALFORMED_JSON),
            (b'{"command_id": "n", "action": "move", "yaw_deg": NaN, "pitch_deg": 0}', ErrorCode.INPUT_MALFORMED_JSON),
            (env({"command_id": "a", "action": "jump"}), ErrorCode.INPUT_INVALID_DATA),
            (env({"yaw": {}, "received_unix_ms": 0}, T.MOTOR_TELEMETRY), ErrorCode.INPUT_INVALID_DATA),
            (env({"yaw": axis, "received_unix_ms": 0}, T.MOTOR_TELEMETRY), ErrorCode.INPUT_UNEXPECTED_TYPE),
            (b"x" * (64 * 1024 + 1), ErrorCode.INPUT_TOO_LARGE),
        ]
        for payload, code in cases:
            fake_broker.inject(CMD_TOPIC, payload)
            assert [(m.type, m.data["code"], m.data["topic"]) for m in g.new()] == [(T.ERROR, code, CMD_TOPIC)]
        # a command whose id and action can still be read is answered with `rejected` at once too, so the
        # scheduler never waits for its move timeout (the id and action of "a jump" are not a command's)
        answered = [
            (nan, ErrorCode.INPUT_MALFORMED_JSON, "e"),
            (env({"command_id": "b", "action": "move", "yaw_deg": 10.0}), ErrorCode.INPUT_INVALID_DATA, "b"),
            (env({"command_id": "f", "action": "move", "yaw_deg": 1, "pitch_deg": 0}).replace(
                '"yaw_deg": 1', '"yaw_deg": ' + "9" * 40), ErrorCode.INPUT_NUMBER_OUT_OF_RANGE, "f"),
            (env({"command_id": "g", "action": "move", "yaw_deg": 1, "pitch_deg": 0}).replace(
                '"yaw_deg": 1', '"yaw_deg": 1e999'), ErrorCode.INPUT_NUMBER_OUT_OF_RANGE, "g"),
        ]  # fmt: skip
        for payload, code, cid in answered:
            fake_broker.inject(CMD_TOPIC, payload)
            err, rejected = g.new()
            assert (err.type, err.data["code"]) == (T.ERROR, code)
            assert (rejected.data["kind"], rejected.data["command_id"], rejected.data["action"]) == (
                "rejected",
                cid,
                "move",
            )
            assert rejected.data["reason"].startswith(f"{code}: ")
        assert nothing_written(master)
        g.command("d", "stop")  # and a valid command still goes out
        assert read_line(master) == b"STOP\n"
    finally:
        g.gw.stop()


def test_a_retained_command_is_refused_and_never_written(firmware):
    master, path = firmware
    broker = FakeBroker()
    stale = make_envelope(
        "fgc/rig1/scheduler",
        T.MOTOR_CMD,
        {"command_id": "stale", "action": "move", "yaw_deg": 45.0, "pitch_deg": 10.0},
        1,
    )
    broker.inject(CMD_TOPIC, json.dumps(stale), retain=True)
    g = Gateway(broker, path)
    g.gw.start()
    try:
        out = g.wait_event("link_up")
        assert kinds(out) == [T.SERVICE_STATUS, T.ERROR, "rejected", "link_up"]
        assert out[1].data["code"] == ErrorCode.INPUT_RETAINED
        assert out[2].data["command_id"] == "stale" and out[2].data["reason"].startswith("input.retained: ")
        assert nothing_written(master)
    finally:
        g.gw.stop()


def test_a_command_further_from_now_than_its_expiry_is_refused_either_way(fake_broker, firmware):
    master, path = firmware
    g = Gateway(fake_broker, path)
    now_ms = 1_765_000_000_000
    g.gw.wall_ms = lambda: now_ms  # the gateway's clock; the envelope times below are set against it
    g.gw.start()
    try:
        g.wait_event("link_up")

        def command(command_id: str, time_ms: int) -> str:
            data = {"command_id": command_id, "action": "move", "yaw_deg": 30.0, "pitch_deg": 0.0}
            return json.dumps(make_envelope("fgc/rig1/scheduler", T.MOTOR_CMD, data, 1, time_ms=time_ms))

        for cid, age_ms in (("old", 5001), ("ahead", -5001)):  # the registry's 5 s, either way
            fake_broker.inject(CMD_TOPIC, command(cid, now_ms - age_ms))
            err, rejected = g.new()
            assert (err.type, err.data["code"]) == (T.ERROR, ErrorCode.INPUT_EXPIRED)
            assert (rejected.data["kind"], rejected.data["command_id"]) == ("rejected", cid)
            assert rejected.data["reason"].startswith("input.expired: ")
        assert nothing_written(master)
        fake_broker.inject(CMD_TOPIC, command("fresh", now_ms - 5000))  # 5 s old is still fresh
        assert read_line(master) == b"MOVE 3000,0\n"
    finally:
        g.gw.stop()


def test_commands_are_published_with_their_message_expiry(fake_broker):
    scheduler = client(fake_broker, "scheduler")
    scheduler.publish(T.MOTOR_CMD, {"command_id": "c1", "action": "stop"})
    scheduler.publish(T.CONTROL_RESULT, {"correlation_id": "c", "accepted": True})
    assert [(m.type, m.expiry_s) for m in fake_broker.sent] == [(T.MOTOR_CMD, 5), (T.CONTROL_RESULT, None)]


def test_malformed_lines_are_counted_reported_and_the_gateway_keeps_working(fake_broker, firmware):
    master, path = firmware
    g = Gateway(fake_broker, path, reply_timeout_s=0.5)
    g.gw.start()
    try:
        g.wait_event("link_up")
        os.write(master, b"garbage\nST Y:zz\n\xff\xfe\x00\n")
        os.write(master, b"A" * 5000)  # no LF: must be capped, not buffered
        os.write(master, b"B" * 5000 + b"\n")
        os.write(master, b"ST Y:0,3")
        time.sleep(0.2)  # the pause is the test: a partial line the next write completes, in two reads
        os.write(master, b"00,1\n")
        tele = g.wait("telemetry", lambda m: m.type == T.MOTOR_TELEMETRY)[-1].data
        assert tele["yaw"]["counts"] == 300 and "pitch" not in tele and tele["malformed_lines"] == 4
        rep = g.wait_event("malformed_lines", malformed_lines=4)[-1]
        assert rep.data["last_malformed"] == "A" * 256

        for i in range(200):
            os.write(master, b"noise %d\n" % i)
        g.wait_event("malformed_lines", malformed_lines=204)
        reports = [
            m for m in fake_broker.sent_by("motor_gateway", T.MOTOR_EVENT) if m.data["kind"] == "malformed_lines"
        ]
        assert 2 <= len(reports) <= 4, "a burst of garbage is reported about once a second, never per line"

        g.command("c1", "home")
        assert read_line(master) == b"HOME\n"  # the firmware never answers
        rej = g.wait_event("rejected", command_id="c1")[-1]
        assert "no reply" in rej.data["reason"]
        os.write(master, b"ST Y:3,0,8\n")
        g.wait_event("fault")
        assert "link_down" not in kinds(fake_broker.sent_by("motor_gateway"))
    finally:
        g.gw.stop()


def test_a_silent_firmware_is_a_lost_link_and_the_gateway_reopens(fake_broker, firmware):
    master, path = firmware
    g = Gateway(fake_broker, path, silence_timeout_s=1.0, reconnect_s=0.3)
    g.gw.start()
    try:
        g.wait_event("link_up")
        down = g.wait_event("link_down")[-1]
        assert "no data" in down.data["reason"]
        g.wait_event("link_up")
        os.write(master, b"ST Y:0,5,1\n")
        assert g.wait("telemetry", lambda m: m.type == T.MOTOR_TELEMETRY)[-1].data["yaw"]["counts"] == 5
    finally:
        g.gw.stop()


def test_build_takes_the_bus_it_is_given(fake_broker, firmware):
    with open(REPO / "config" / "sim.toml", "rb") as f:
        table = tomllib.load(f)["motor_gateway"]
    bus = FakeBus(fake_broker, "rig1", "motor_gateway")
    assert build(service_config("motor_gateway", MotorGatewaySettings(**table)), bus=bus).bus is bus
