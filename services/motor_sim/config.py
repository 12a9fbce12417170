"""Typed settings of the [motor_sim] table (and its [motor_sim.yaw] / [motor_sim.pitch] sub-tables)."""

from __future__ import annotations

from pydantic import Field, model_validator

from fgc_common.config import Section

from .physics import AxisParams


class SimAxisSettings(Section):
    max_speed_counts_s: float = Field(..., gt=0, le=1e7, description="velocity limit")
    accel_counts_s2: float = Field(..., gt=0, le=1e9, description="acceleration limit")
    min_counts: int = Field(..., ge=-(2**31), le=2**31 - 1, description="soft limit low: MOVE below is refused")
    max_counts: int = Field(..., ge=-(2**31), le=2**31 - 1, description="soft limit high")
    overshoot_counts: int = Field(0, ge=0, le=100_000, description="passes the target by this much, then settles back")
    noise_counts: int = Field(0, ge=0, le=1000, description="encoder jitter (+-) while moving")
    standstill_ms: int = Field(50, ge=0, le=60_000, description="still this long before the standstill flag is set")
    start_counts: int = Field(0, description="position at power-up")

    @model_validator(mode="after")
    def _limits(self) -> SimAxisSettings:
        if self.min_counts >= self.max_counts:
            raise ValueError("min_counts must be below max_counts")
        if not self.min_counts <= self.start_counts <= self.max_counts:
            raise ValueError("start_counts must lie inside [min_counts, max_counts]")
        return self

    def params(self) -> AxisParams:
        return AxisParams(**self.model_dump())


class MotorSimSettings(Section):
    pty_link: str = Field("run/motor-sim.pty", description="stable symlink to the pty; '' = no pty")
    tcp_host: str = Field("127.0.0.1", description="TCP listen address")
    tcp_port: int = Field(0, ge=0, le=65535, description="TCP listen port; 0 = no TCP listener")
    telemetry_hz: float = Field(20.0, gt=0, le=1000, description="ST lines per second")
    physics_hz: float = Field(200.0, gt=0, le=5000, description="physics steps per second (and trace lines)")
    seed: int = Field(1, description="seed of the encoder-noise RNG")
    report_pitch: bool = Field(True, description="false: ST lines carry the yaw axis only")
    trace_path: str = Field("", description="append one JSON line of true state per physics step; '' = off")
    yaw: SimAxisSettings
    pitch: SimAxisSettings

    @model_validator(mode="after")
    def _some_transport(self) -> MotorSimSettings:
        if not self.pty_link and not self.tcp_port:
            raise ValueError("set pty_link or tcp_port: the simulator needs at least one port")
        return self
