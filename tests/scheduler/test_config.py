"""The [scheduler] table: the shipped config loads, grids from lists and ranges, bad values fail by name."""

from __future__ import annotations

from pathlib import Path

import pytest

from fgc_common.config import ConfigError, load_config
from scheduler.config import SchedulerSettings

REPO = Path(__file__).resolve().parents[2]


def load(tmp_path: Path, scheduler_toml: str):
    p = tmp_path / "rig.toml"
    p.write_text('[rig]\nname = "rig1"\n\n' + scheduler_toml)
    return load_config("scheduler", SchedulerSettings, p).service


def test_the_shipped_sim_config_loads():
    s = load_config("scheduler", SchedulerSettings, REPO / "config" / "sim.toml").service
    grid = s.build_grid()
    assert len(grid) == 10 and grid[0].yaw_deg == -60.0 and grid[5].yaw_deg == 60.0  # serpentine row 2


def test_grid_from_ranges(tmp_path):
    s = load(
        tmp_path,
        "[scheduler]\n[scheduler.grid]\n"
        "yaw_deg = {start = -20.0, stop = 20.0, step = 10.0}\n"
        "pitch_deg = {start = 0.0, stop = 10.0, step = 5.0}\n",
    )
    grid = s.build_grid()
    assert len(grid) == 15
    assert [w.yaw_deg for w in grid.points[:6]] == [-20.0, -10.0, 0.0, 10.0, 20.0, 20.0]
    assert s.build_grid().points == grid.points


def test_grid_mixing_a_list_and_a_range(tmp_path):
    s = load(
        tmp_path, "[scheduler.grid]\nyaw_deg = [5.0]\npitch_deg = {start = 0.0, stop = 2.0, step = 1.0}\n[scheduler]\n"
    )
    assert [(w.yaw_deg, w.pitch_deg) for w in s.build_grid().points] == [(5.0, 0.0), (5.0, 1.0), (5.0, 2.0)]


@pytest.mark.parametrize(
    "toml,needle",
    [
        ("[scheduler]\nintervall_s = 2.0\n", "intervall_s"),
        ("[scheduler]\ninterval_s = 0\n", "interval_s"),
        ("[scheduler]\ncontrol_code = 3\n", "control_code"),
        ("[scheduler]\ntarget_hdg = 360.0\n", "target_hdg"),
        ("[scheduler]\n[scheduler.grid]\nyaw_deg = {start = 0.0, stop = 10.0, step = -1.0}\n", "does not lead"),
        ("[scheduler]\n[scheduler.grid]\nyaw_deg = []\n", "empty"),
        ("[scheduler]\n[scheduler.grid]\nyaw_deg = [0.0, 200.0]\n", "outside yaw_limits_deg"),
        ("[scheduler]\n[scheduler.grid]\npitch_deg = [95.0]\n", "outside pitch_limits_deg"),
        ("[scheduler]\nyaw_limits_deg = [10.0, -10.0]\n[scheduler.grid]\nyaw_deg = [0.0]\n", "must be below"),
        ("[scheduler]\nyaw_limits_deg = [-90.0, 90.0]\ntarget_hdg = 180.0\n", "target_hdg 180.0 outside"),
    ],
)
def test_bad_values_fail_at_start_naming_the_problem(tmp_path, toml, needle):
    with pytest.raises(ConfigError, match=needle):
        load(tmp_path, toml)
