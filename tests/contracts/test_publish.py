"""Every publisher, alone on a real broker, made to publish every type the registry lists it for: each
message validates and arrives on the registry's topic with the registry's QoS and retain flag as the
publisher sent them (the contract probe sees both; its teardown checks every message)."""

from __future__ import annotations

import json
import os

import pytest

from fgc_common.envelope import make_envelope
from fgc_common.registry import EventType
from tests.encoder_worker.helpers import asymmetric, frame_event, write_frame
from tests.harness.bus_probe import Probe, Received
from tests.harness.contract_check import problems

from . import runners

T = EventType
R = "fgc/rig1"
pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

# what each scenario below makes its service publish; test_matrix.py compares it with the registry
PRODUCES: dict[str, set[str]] = {
    "scheduler": {T.SERVICE_STATUS, T.ERROR, T.SCHEDULER_STATE, T.MOTOR_CMD, T.CAMERA_TRIGGER, T.CONTROL_RESULT},
    "motor_gateway": {T.SERVICE_STATUS, T.ERROR, T.MOTOR_TELEMETRY, T.MOTOR_EVENT},
    "camera_service": {T.SERVICE_STATUS, T.ERROR, T.CAMERA_STATUS, T.CAMERA_FRAME},
    "encoder_worker": {T.SERVICE_STATUS, T.ERROR, T.IMAGE_STORED},
    "recorder": {T.SERVICE_STATUS, T.ERROR, T.RECORDER_GAP, T.RETENTION_DELETED},
    "operator": {T.CONTROL_SET},
}


def from_source(probe: Probe, source: str) -> list[Received]:
    out = []
    for m in list(probe.messages):
        try:
            if m.payload and m.json.get("source") == source:
                out.append(m)
        except (ValueError, AttributeError):
            continue
    return out


def seen_types(probe: Probe, source: str) -> set[str]:
    return {m.json["type"] for m in from_source(probe, source)}


def wait_all(probe: Probe, source: str, service: str) -> list[Received]:
    probe.wait_for(lambda _: PRODUCES[service] <= seen_types(probe, source), 30, f"{service} publishing each type")
    return from_source(probe, source)


def assert_kept(msgs: list[Received]) -> None:
    bad = [p for m in msgs for p in problems(m.topic, m.payload, qos=m.qos, retain=m.retained)]
    assert not bad, "\n".join(bad)


def axis(deg: float) -> dict:
    return {"state": "idle", "counts": round(deg * 100), "degrees": deg, "flags": 1, "standstill": True, "fault": False}


def test_scheduler(broker, contract_probe):
    p = contract_probe
    with runners.scheduler(broker) as r:
        p.wait_type(T.SCHEDULER_STATE, timeout=15)
        telemetry = {"yaw": axis(5.0), "pitch": axis(0.0), "received_unix_ms": 1}
        p.send(f"{R}/motor/telemetry", T.MOTOR_TELEMETRY, telemetry, qos=0)  # -> a move to waypoint 0
        p.wait_type(T.MOTOR_CMD)
        p.send(f"{R}/motor/telemetry", T.MOTOR_TELEMETRY, {**telemetry, "yaw": axis(0.0)}, qos=0)  # -> trigger
        p.send(f"{R}/control/set", T.CONTROL_SET, {"interval_s": 3.0})  # -> result
        p.send_raw(f"{R}/control/set", b"{nope")  # -> error
        msgs = wait_all(p, r.source, "scheduler")
        assert_kept(msgs)
    # the probe sees retain as published: the state is retained, live events are not
    assert {m.retained for m in msgs if m.type == T.SCHEDULER_STATE} == {True}
    assert {m.retained for m in msgs if m.type == T.MOTOR_CMD} == {False}


def test_motor_gateway(broker, contract_probe):
    p = contract_probe
    with runners.motor_gateway(broker) as r:
        p.wait_type(T.MOTOR_EVENT, timeout=15, where=lambda m: m.data["kind"] == "link_up")
        os.write(r.extra["firmware"], b"ST Y:0,100,1 P:0,200,1\n")  # -> telemetry
        p.send_raw(f"{R}/motor/cmd", b"{nope")  # -> error
        assert_kept(wait_all(p, r.source, "motor_gateway"))


def test_encoder_worker(broker, contract_probe, tmp_path):
    p = contract_probe
    with runners.encoder_worker(broker, tmp_path) as r:
        p.wait_type(T.SERVICE_STATUS, timeout=15, where=lambda m: m.json["source"] == r.source)
        path, header = write_frame(r.extra["spool"], "cap-c", "cam0", asymmetric(16, 24), "Mono8")
        p.send(f"{R}/camera/cam0/frame", T.CAMERA_FRAME, frame_event(path, header))  # -> stored
        p.send_raw(f"{R}/camera/cam0/frame", b"{nope")  # -> error
        assert_kept(wait_all(p, r.source, "encoder_worker"))


def test_recorder(broker, contract_probe, tmp_path):
    p = contract_probe
    from fgc_common.clock import unix_ms
    from recorder.retention import RetentionSettings
    from tests.recorder.test_reconcile import sidecar

    sidecar(tmp_path / "data", "cap-old", "cam0", unix_ms() - 3 * 86_400_000, b"x")  # -> retention deleted
    retention = RetentionSettings(image_max_age_days=1.0, check_s=0.2)
    with runners.recorder(broker, tmp_path, retention=retention) as r:
        p.wait_type(T.SERVICE_STATUS, timeout=15, where=lambda m: m.json["source"] == r.source)
        for seq in (1, 3):  # 2 is missing -> a gap
            env = make_envelope(f"{R}/gappy", T.MOTOR_CMD, {"command_id": f"c{seq}", "action": "stop"}, seq)
            p.send_raw(f"{R}/motor/cmd", json.dumps(env))
        p.send_raw(f"{R}/nobody/listens/here", b"{nope")  # -> error (no consumer reports it)
        assert_kept(wait_all(p, r.source, "recorder"))


def test_camera_service(broker, contract_probe, tmp_path, fake_cameras):
    """The only row that needs a fake camera: a frame needs a camera."""
    reason = runners.needs_binary()
    if reason:
        pytest.skip(reason)
    cams = fake_cameras(1, first=71)
    p = contract_probe
    with runners.camera_service(broker, tmp_path, p, cameras=[cams[0].host]) as r:
        p.wait_type(T.CAMERA_STATUS, timeout=30, where=lambda m: m.data["online"])
        trigger = {"capture_id": "cap-c", "unix_ms": 1, "yaw_deg": 0.0, "pitch_deg": 0.0}
        p.send(f"{R}/camera/cmd/trigger", T.CAMERA_TRIGGER, trigger)  # -> frame
        p.send_raw(f"{R}/camera/cmd/trigger", b"{nope")  # -> error
        assert_kept(wait_all(p, r.source, "camera_service"))


def test_operator(broker, contract_probe, tmp_path):
    p = contract_probe
    cli = runners.operator_cli(broker, tmp_path, "interval", "4", "--timeout", "2")
    try:
        cli.communicate(timeout=30)  # no scheduler: it gives up; its request went out all the same
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    assert_kept(wait_all(p, f"{R}/operator", "operator"))
