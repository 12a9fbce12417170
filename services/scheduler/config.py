"""The [scheduler] config table as a typed model (unknown keys are an error), and its core config."""

from __future__ import annotations

from pydantic import Field, model_validator

from fgc_common import registry
from fgc_common.config import Section
from fgc_common.control import HEADING_MAX, HEADING_MIN, MAX_INTERVAL_S, ControlCode

from .control import heading_to_yaw
from .grid import Grid, axis_values


class AxisRange(Section):
    start: float = Field(description="first value, degrees")
    stop: float = Field(description="last value (included when a whole number of steps away), degrees")
    step: float = Field(description="spacing, degrees; its sign must lead from start to stop")


AxisSpec = list[float] | AxisRange


class GridSettings(Section):
    yaw_deg: AxisSpec = Field([0.0], description="yaw waypoints: a list, or {start, stop, step}")
    pitch_deg: AxisSpec = Field([0.0], description="pitch rows: a list, or {start, stop, step}")


class SchedulerSettings(Section):
    control_code: ControlCode = Field(
        ControlCode.SCAN, description="0 = scan grid, 1 = point yaw at target_hdg, pitch held"
    )
    target_hdg: float | None = Field(
        0.0, ge=HEADING_MIN, lt=HEADING_MAX, description="heading for control code 1, degrees"
    )
    active: bool = Field(True, description="capture running at start (false = paused)")
    interval_s: float = Field(
        2.0, gt=0.0, le=MAX_INTERVAL_S, description="from the end of one capture to the next move"
    )
    settle_tolerance_deg: float = Field(0.05, gt=0.0, le=10.0, description="max |encoder - target| per axis")
    settle_ms: int = Field(150, ge=0, le=60000, description="both axes still and in tolerance this long")
    move_timeout_s: float = Field(15.0, gt=0.0, description="a move not settled by then: STOP, skip the waypoint")
    trigger_timeout_s: float = Field(5.0, gt=0.0, description="cameras not all answered by then: error, advance")
    restore_state: bool = Field(True, description="resume from our retained state at start")
    restore_wait_s: float = Field(2.0, ge=0.0, le=30.0, description="how long to wait for the retained state")
    telemetry_gap_s: float = Field(1.0, gt=0.0, description="a longer telemetry gap restarts the settle time")
    telemetry_stale_s: float = Field(3.0, gt=0.0, description="no move is commanded on older telemetry")
    yaw_limits_deg: tuple[float, float] = Field((-180.0, 180.0), description="reachable yaw [min, max], degrees")
    pitch_limits_deg: tuple[float, float] = Field((-45.0, 90.0), description="reachable pitch [min, max], degrees")
    grid: GridSettings = Field(default_factory=GridSettings, description="the scan grid")

    @model_validator(mode="after")
    def _check(self) -> SchedulerSettings:
        for name, (lo, hi) in (("yaw_limits_deg", self.yaw_limits_deg), ("pitch_limits_deg", self.pitch_limits_deg)):
            if not lo < hi:
                raise ValueError(f"{name}: min {lo} must be below max {hi}")
        grid = self.build_grid()  # raises ValueError with the reason, reported with the key by load_config
        if len(grid) > registry.MAX_GRID_POINTS:
            raise ValueError(
                f"grid of {len(grid)} waypoints: at most {registry.MAX_GRID_POINTS} (its state carries them all)"
            )
        for wp in grid.points:
            if not self.yaw_limits_deg[0] <= wp.yaw_deg <= self.yaw_limits_deg[1]:
                raise ValueError(f"grid yaw {wp.yaw_deg} outside yaw_limits_deg {list(self.yaw_limits_deg)}")
            if not self.pitch_limits_deg[0] <= wp.pitch_deg <= self.pitch_limits_deg[1]:
                raise ValueError(f"grid pitch {wp.pitch_deg} outside pitch_limits_deg {list(self.pitch_limits_deg)}")
        if self.control_code == ControlCode.POINT and self.target_hdg is None:
            raise ValueError("control_code 1 needs target_hdg")
        if self.target_hdg is not None and heading_to_yaw(self.target_hdg, self.yaw_limits_deg) is None:
            raise ValueError(f"target_hdg {self.target_hdg} outside yaw_limits_deg {list(self.yaw_limits_deg)}")
        return self

    def build_grid(self) -> Grid:
        def spec(v: AxisSpec):
            return v.model_dump() if isinstance(v, AxisRange) else v

        return Grid(axis_values(spec(self.grid.yaw_deg)), axis_values(spec(self.grid.pitch_deg)))
