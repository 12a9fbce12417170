"""Typed settings of the [motor_gateway] table and its per-axis calibration sub-tables."""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from fgc_common.config import Section

from .geometry import Axis


class AxisCalibration(Section):
    counts_per_degree: float = Field(..., description="encoder counts per degree; negative reverses the axis")
    zero_counts: int = Field(0, description="counts at 0 degrees")
    min_deg: float = Field(..., ge=-36_000, le=36_000, description="soft limit low (degrees)")
    max_deg: float = Field(..., ge=-36_000, le=36_000, description="soft limit high (degrees)")
    wrap: bool = Field(False, description="continuous axis: targets are headings taken modulo 360")

    @model_validator(mode="after")
    def _check(self) -> AxisCalibration:
        if not math.isfinite(self.counts_per_degree) or self.counts_per_degree == 0:
            raise ValueError("counts_per_degree must be finite and non-zero")
        if self.min_deg >= self.max_deg:
            raise ValueError("min_deg must be below max_deg")
        return self

    def axis(self, name: str) -> Axis:
        return Axis(name, **self.model_dump())


class MotorGatewaySettings(Section):
    port: str = Field(
        "run/motor-sim.pty",
        min_length=1,
        description="serial device path, or any pyserial URL such as socket://host:port",
    )
    baudrate: int = Field(115200, gt=0, le=10_000_000, description="serial speed (ignored by socket://)")
    reconnect_s: float = Field(1.0, gt=0, le=300, description="retry period while the port is gone")
    reply_timeout_s: float = Field(1.0, gt=0, le=60, description="OK/ERR must arrive within this")
    silence_timeout_s: float = Field(
        3.0, ge=0, le=3600, description="no line for this long: link down and reopen; 0 = off"
    )
    malformed_report_s: float = Field(
        1.0, gt=0, le=3600, description="at most one malformed_lines event per this period"
    )
    yaw: AxisCalibration
    pitch: AxisCalibration
