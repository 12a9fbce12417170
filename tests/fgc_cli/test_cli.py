"""`fgc control` through typer's CliRunner: bad requests refused before anything is sent (with the
schema's message, exit 2), a real scheduler's answer printed, a clear message when nobody answers."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from fgc_cli.main import EXIT_NO_ANSWER, EXIT_REFUSED, EXIT_REJECTED, app
from fgc_common.registry import EventType
from tests.harness.broker import free_port

pytestmark = pytest.mark.timeout(60)

runner = CliRunner()

REFUSED = [
    (["point", "nan"], "target_hdg: nan is not a finite number"),
    (["point", "inf"], "target_hdg: inf is not a finite number"),
    (["point", "360"], "target_hdg: 360.0 is greater than or equal to the maximum of 360"),
    (["interval", "0"], "interval_s: 0.0 is less than or equal to the minimum of 0"),
    (["interval", "86401"], "interval_s: 86401.0 is greater than the maximum of 86400"),
    (["raw", '{"control_code": 5}'], "control_code: 5 is not one of [0, 1]"),
    (["raw", '{"control_code": 1, "target_hdg": 90, "speed": 3}'], "('speed' was unexpected)"),
    (["raw", '{"target_hdg": NaN}'], "not JSON: NaN is not valid JSON"),
    (["raw", "[1, 2]"], "the request must be a JSON object"),
    (["raw", "{}"], "(root): {} should be non-empty"),
]


def control(config, *args: str, timeout: float = 5.0):
    return runner.invoke(app, ["control", *args, "--config", str(config), "--timeout", str(timeout)])


def offline_config(tmp_path):
    """A rig file whose broker port has nobody listening: a command that tried to send would fail there."""
    path = tmp_path / "nobroker.toml"
    path.write_text(f'[rig]\nname = "rig1"\n[broker]\nhost = "127.0.0.1"\nport = {free_port()}\n')
    return path


@pytest.mark.parametrize("args,message", REFUSED, ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_a_bad_request_is_refused_at_once_with_the_schemas_message(tmp_path, args, message):
    res = control(offline_config(tmp_path), *args)
    assert res.exit_code == EXIT_REFUSED, res.output
    assert "refused before sending" in res.stderr and message in res.stderr, res.stderr
    assert "broker" not in res.stderr  # it never got as far as connecting


def test_refused_requests_never_reach_the_bus_and_no_scheduler_is_a_clear_timeout(rig_config, probe):
    cfg = rig_config()
    for args, _ in REFUSED:
        assert control(cfg, *args).exit_code == EXIT_REFUSED
    res = control(cfg, "interval", "5", timeout=1.0)  # valid, sent, but nobody answers
    assert res.exit_code == EXIT_NO_ANSWER
    assert "no answer on fgc/rig1/control/result within 1 s: is the scheduler of rig 'rig1' running" in res.stderr
    # the one request on the bus is the valid one: every refused one stayed local
    sent = probe.wait_type(EventType.CONTROL_SET)
    assert [(m.data["interval_s"], m.json["source"]) for m in probe.of_type(EventType.CONTROL_SET)] == [
        (5.0, "fgc/rig1/operator")
    ]
    assert sent[0].data["correlation_id"].startswith("cli-")


def test_no_broker_is_a_clear_message(tmp_path):
    res = control(offline_config(tmp_path), "pause", timeout=1.0)
    assert res.exit_code == EXIT_REFUSED and "cannot reach the broker at 127.0.0.1:" in res.stderr


def test_a_real_scheduler_answers_and_its_result_is_printed(rig_config, probe, stack):
    cfg = rig_config(scheduler={"restore_wait_s": 0.0, "active": False, "yaw_limits_deg": [-90.0, 90.0]})
    s = stack(cfg)
    s.start("scheduler")
    probe.wait_type(EventType.SCHEDULER_STATE, timeout=15)
    res = control(cfg, "interval", "5")
    assert res.exit_code == 0, res.output
    answer = json.loads(res.stdout)
    assert (answer["accepted"], answer["applied"]) == (True, {"interval_s": 5.0})
    assert answer["correlation_id"].startswith("cli-") and answer["request_id"]

    res = control(cfg, "raw", '{"control_code": 1, "target_hdg": 45, "correlation_id": "op-7"}')
    assert res.exit_code == 0 and json.loads(res.stdout)["correlation_id"] == "op-7"

    res = control(cfg, "point", "180")  # a valid heading, but outside this rig's yaw limits
    assert res.exit_code == EXIT_REJECTED
    answer = json.loads(res.stdout)
    assert answer["accepted"] is False and "outside the yaw limits" in answer["reason"]
    probe.wait_type(EventType.SCHEDULER_STATE, where=lambda m: m.data["interval_s"] == 5.0)
