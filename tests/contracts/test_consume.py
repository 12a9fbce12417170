"""Every consumer against every example of what it consumes, on a real broker, the service alone:
each valid example accepted, each invalid one rejected with its documented code (matrix.py)."""

from __future__ import annotations

import pytest

from fgc_common.registry import EventType
from tests.harness.bus_probe import Probe

from . import judges, runners
from .matrix import ConsumeRow, consume_rows

T = EventType
pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

# every (service, type) the registry says is consumed, with the topic parameters its subscription takes;
# test_matrix.py fails when the registry has a pair this table lacks (or the other way round)
CONSUMES: dict[tuple[str, str], dict[str, str]] = {
    ("scheduler", T.SERVICE_STATUS): {"service": "camera_service"},  # it follows the camera-service only
    ("scheduler", T.MOTOR_TELEMETRY): {},
    ("scheduler", T.MOTOR_EVENT): {},
    ("scheduler", T.CONTROL_SET): {},
    ("scheduler", T.SCHEDULER_STATE): {},  # its own retained state, taken at start
    ("scheduler", T.CAMERA_FRAME): {"label": "cam0"},
    ("scheduler", T.CAMERA_STATUS): {"label": "cam0"},
    ("motor_gateway", T.MOTOR_CMD): {},
    ("camera_service", T.CAMERA_TRIGGER): {},
    ("encoder_worker", T.CAMERA_FRAME): {"label": "cam0"},
    ("operator", T.CONTROL_RESULT): {},
    **{("recorder", t): {} for t in T},  # the recorder takes every channel
}


def judge(service: str, event_type: str, rows: list[ConsumeRow], broker, probe: Probe, tmp_path) -> dict:
    params = CONSUMES[(service, event_type)]
    if service == "scheduler" and event_type == T.SCHEDULER_STATE:
        # restore_wait_s > 0: an accepted state is applied at once, a refused one is waited out
        return judges.by_retained_restore(
            probe, "fgc/rig1/scheduler", rows, lambda: runners.scheduler(broker, restore_wait_s=1.0), **params
        )
    if service == "scheduler":
        with runners.scheduler(broker) as r:
            probe.wait_type(T.SCHEDULER_STATE, timeout=15)
            return judges.by_errors(probe, r.source, rows, **params)
    if service == "motor_gateway":
        with runners.motor_gateway(broker) as r:
            probe.wait_type(T.MOTOR_EVENT, timeout=15, where=lambda m: m.data["kind"] == "link_up")
            return judges.by_errors(probe, r.source, rows, **params)
    if service == "encoder_worker":
        with runners.encoder_worker(broker, tmp_path) as r:
            probe.wait_type(T.SERVICE_STATUS, timeout=15, where=lambda m: m.json["source"] == r.source)
            return judges.by_errors(probe, r.source, rows, **params)
    if service == "camera_service":
        reason = runners.needs_binary()
        if reason:
            pytest.skip(reason)
        with runners.camera_service(broker, tmp_path, probe) as r:
            return judges.by_errors(probe, r.source, rows, **params)
    if service == "recorder":
        with runners.recorder(broker, tmp_path) as r:
            probe.wait_type(T.SERVICE_STATUS, timeout=15, where=lambda m: m.json["source"] == r.source)
            return judges.by_store(probe, r.extra["db"], rows, **params)
    if service == "operator":
        return judge_operator(rows, broker, probe, tmp_path)
    raise AssertionError(f"no way to run {service} in the matrix")


def judge_operator(rows: list[ConsumeRow], broker, probe: Probe, tmp_path) -> dict:
    """`fgc control pause` waits for its result: meanwhile every row goes to control/result (none is
    its answer); then its answer, which it prints."""
    cli = runners.operator_cli(broker, tmp_path, "pause", "--timeout", "60")
    try:
        request = probe.wait_type(T.CONTROL_SET, timeout=20)[0]
        verdicts = judges.by_errors(probe, "fgc/rig1/operator", rows)
        answer = {"correlation_id": request.data["correlation_id"], "request_id": request.json["id"], "accepted": True}
        probe.send("fgc/rig1/control/result", T.CONTROL_RESULT, {**answer, "applied": {"active": False}})
        out, err = cli.communicate(timeout=20)
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    assert cli.returncode == 0 and '"accepted": true' in out, (out, err)
    return verdicts


@pytest.mark.parametrize("service,event_type", sorted(CONSUMES), ids=str)
def test_every_valid_example_is_accepted_and_every_invalid_one_rejected_with_its_code(
    service, event_type, broker, contract_probe, tmp_path
):
    rows = consume_rows(service, event_type)
    verdicts = judge(service, event_type, rows, broker, contract_probe, tmp_path)
    bad = judges.mismatches(rows, verdicts)
    assert not bad, f"{service} on {event_type}:\n" + "\n".join(bad)
