"""The recorder CLI against a real store: captures, events, gaps, rejected, replay, export-mcap, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from recorder.cli import app
from tests.harness.broker import REPO
from tests.harness.bus_probe import Probe

pytestmark = pytest.mark.integration

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_captures_table_and_json(recorded, rig_config):
    cfg = str(rig_config())
    res = run("--config", cfg, "captures")
    assert res.exit_code == 0, res.output
    header, row = res.output.splitlines()[:2]
    assert header.split()[:2] == ["capture_id", "trigger"] and row.startswith("capA") and "cam0" in row
    res = run("--config", cfg, "captures", "--json")
    caps = json.loads(res.output)
    assert [c["capture_id"] for c in caps] == ["capA"]
    assert caps[0]["files"][0]["path"] == "data/cam0/1700000000000.jxl" and caps[0]["complete"]
    res = run("--config", cfg, "captures", "--id", "capA")
    assert "cam0: data/cam0/1700000000000.jxl (1234 bytes, 480x640)" in res.output


def test_events_filters(recorded, rig_config):
    db, sent = recorded
    res = run(
        "--db",
        str(db),
        "--config",
        str(rig_config()),
        "events",
        "--type",
        "fgc.motor.cmd.v1",
        "--since",
        "1700000000500",
        "--until",
        "2023-11-14T22:13:21.500Z",
        "--json",
    )
    assert res.exit_code == 0, res.output
    ids = [json.loads(line)["id"] for line in res.output.splitlines()]
    assert ids == [e["id"] for e in sent[4:14]]  # commands 5..14: times [20.500, 21.500)
    res = run("--db", str(db), "events", "--capture", "capA")
    assert res.exit_code == 0 and len(res.output.splitlines()) == 4  # header + trigger, frame, stored


def test_gaps_and_rejected_empty_store_tables(recorded, rig_config):
    cfg = str(rig_config())
    assert run("--config", cfg, "gaps").output.split() == [
        "detected",
        "(UTC)",
        "source",
        "expected",
        "received",
        "missing",
    ]
    assert json.loads(run("--config", cfg, "rejected", "--json").output) == []


def test_export_mcap_command(recorded, rig_config, tmp_path):
    out = tmp_path / "x.mcap"
    res = run("--config", str(rig_config()), "export-mcap", str(out), "--type", "fgc.motor.cmd.v1")
    assert res.exit_code == 0 and "wrote 20 events on 1 channels" in res.output and out.stat().st_size > 0


def test_replay_refuses_the_live_rig_without_a_target(recorded, rig_config):
    res = runner.invoke(app, ["--config", str(rig_config()), "replay", "--speed", "0"])
    assert res.exit_code == 2 and "live rig" in res.output


def test_replay_command_to_another_rig_under_the_replay_prefix(recorded, rig_config, broker):
    watcher = Probe(broker.host, broker.port, topic="replay/#", client_id="replay-watcher")
    try:
        res = run(
            "--config",
            str(rig_config()),
            *("replay", "--speed", "0", "--to-rig", "rigB", "--prefix", "replay/", "--source", "fgc/rig1/tester"),
        )
        assert res.exit_code == 0 and "replayed 23 events (23 acknowledged)" in res.output
        watcher.wait_for(
            lambda m: len([x for x in m if x.topic.startswith("replay/fgc/rigB/")]) == 23, what="23 replayed"
        )
    finally:
        watcher.close()


def test_replay_outside_the_replay_users_grant_is_refused_before_anything_is_sent(recorded, rig_config):
    # the broker would acknowledge and drop every one of them (its ACL denies fgc/rigB/# to `replay`)
    res = runner.invoke(
        app,
        ["--config", str(rig_config()), "replay", "--speed", "0", "--to-rig", "rigB", "--source", "fgc/rig1/tester"],
    )
    assert res.exit_code == 2, res.output
    assert "only under replay/#" in res.output and "fgc/rigB/" in res.output and "--prefix replay/" in res.output
    assert "replayed" not in res.output


@pytest.mark.parametrize(
    "args,needle",
    [
        (["events", "--since", "yesterday-ish"], "not a time"),
        (["captures", "--limit", "0"], "Invalid value"),
        (["export-mcap", "out.mcap", "--compression", "bzip9"], "unknown compression"),
    ],
)
def test_bad_arguments_fail_clearly(recorded, rig_config, args, needle):
    res = runner.invoke(app, ["--config", str(rig_config()), *args])
    assert res.exit_code == 2 and needle in res.output


def test_missing_database_and_bad_config_fail_clearly(tmp_path):
    res = runner.invoke(app, ["--db", str(tmp_path / "none.sqlite"), "captures"])
    assert res.exit_code == 2 and "no event database" in res.output
    bad = tmp_path / "bad.toml"
    bad.write_text("[recorder]\nbatch_maxx = 3\n")
    res = runner.invoke(app, ["--config", str(bad), "captures"])
    assert res.exit_code == 2 and "batch_maxx" in res.output


def test_runs_as_a_module(recorded, rig_config):
    out = subprocess.run(
        [sys.executable, "-m", "recorder.cli", "--config", str(rig_config()), "captures", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)[0]["capture_id"] == "capA"
