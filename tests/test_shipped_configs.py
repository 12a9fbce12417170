"""The shipped rig files stay valid for every service that reads them (they cannot rot silently)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from encoder_worker.config import EncoderWorkerSettings
from fgc_common.config import load_config
from motor_gateway.config import MotorGatewaySettings
from motor_sim.config import MotorSimSettings
from recorder.config import RecorderSettings
from scheduler.config import SchedulerSettings

CONFIG = Path(__file__).resolve().parents[1] / "config"
MODELS = {
    "motor_gateway": MotorGatewaySettings,
    "motor_sim": MotorSimSettings,
    "scheduler": SchedulerSettings,
    "encoder_worker": EncoderWorkerSettings,
    "recorder": RecorderSettings,
}


@pytest.mark.parametrize("name", ["sim.toml", "rig.example.toml"])
def test_every_python_service_table_validates(name):
    path = CONFIG / name
    tables = tomllib.loads(path.read_text())
    checked = 0
    for table, model in MODELS.items():
        if table not in tables:
            assert name != "sim.toml", f"sim.toml must configure {table}"
            continue
        cfg = load_config(table, model, path)
        assert cfg.table == table
        checked += 1
    assert checked >= 4


def test_the_example_rig_differs_from_the_simulation_where_it_matters():
    rig = tomllib.loads((CONFIG / "rig.example.toml").read_text())
    assert "motor_sim" not in rig
    assert not rig["motor_gateway"]["port"].startswith("run/")
    assert all(not c["device_id"].startswith("127.") for c in rig["camera_service"]["cameras"])
