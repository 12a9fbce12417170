"""Counts <-> degrees per axis: calibration, soft limits and yaw wrap-around (pure, no I/O).

Rules (docs/motor.md):
- degrees = (counts - zero_counts) / counts_per_degree; counts = zero_counts + round(degrees * cpd).
- A non-wrapping axis accepts a target only inside [min_deg, max_deg].
- A wrapping axis (continuous pan) takes a target heading modulo 360 and moves to the equivalent
  angle h + k*360 that lies inside [min_deg, max_deg]; when several do, the one nearest the current
  position (shortest move), else the one nearest 0. Its telemetry degrees are the heading normalised
  to (-180, 180]; the raw counts still tell the physical position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

# A target this far out is a caller bug, not a heading: refuse it instead of taking it modulo 360.
MAX_ABS_TARGET_DEG = 36_000.0
_EPS = 1e-9


class LimitError(ValueError):
    """A target the axis cannot reach; str() is the reason reported to the caller."""


@dataclass(frozen=True)
class Axis:
    name: str
    counts_per_degree: float
    zero_counts: int = 0
    min_deg: float = -180.0
    max_deg: float = 180.0
    wrap: bool = False

    def __post_init__(self) -> None:
        if not math.isfinite(self.counts_per_degree) or self.counts_per_degree == 0:
            raise ValueError(f"{self.name}: counts_per_degree must be finite and non-zero")
        if not self.min_deg < self.max_deg:
            raise ValueError(f"{self.name}: min_deg must be below max_deg")

    # ---- counts -> degrees ------------------------------------------------------------------
    def raw_degrees(self, counts: int) -> float:
        """Physical angle from zero, no normalisation (may exceed 180 on a wrapping axis)."""
        return (counts - self.zero_counts) / self.counts_per_degree

    def degrees(self, counts: int) -> float:
        """What telemetry reports: raw degrees, or for a wrapping axis the heading in (-180, 180]."""
        deg = self.raw_degrees(counts)
        return normalize_180(deg) if self.wrap else deg

    # ---- degrees -> counts ------------------------------------------------------------------
    def target_degrees(self, deg: float, current_counts: int | None = None) -> float:
        """The physical angle a commanded target means, or LimitError with the reason."""
        if not isinstance(deg, (int, float)) or isinstance(deg, bool) or not math.isfinite(deg):
            raise LimitError(f"{self.name}: target {deg!r} is not a finite number")
        if abs(deg) > MAX_ABS_TARGET_DEG:
            raise LimitError(f"{self.name}: target {deg} deg is not a plausible angle")
        if not self.wrap:
            if deg < self.min_deg - _EPS or deg > self.max_deg + _EPS:
                raise LimitError(f"{self.name}: target {deg:g} deg outside limits [{self.min_deg:g}, {self.max_deg:g}]")
            return min(max(deg, self.min_deg), self.max_deg)
        heading = deg % 360.0
        k_lo = math.ceil((self.min_deg - heading - _EPS) / 360.0)
        k_hi = math.floor((self.max_deg - heading + _EPS) / 360.0)
        candidates = [min(max(heading + 360.0 * k, self.min_deg), self.max_deg) for k in range(k_lo, k_hi + 1)]
        if not candidates:
            raise LimitError(
                f"{self.name}: heading {heading:g} deg has no equivalent inside limits "
                f"[{self.min_deg:g}, {self.max_deg:g}]"
            )
        ref = self.raw_degrees(current_counts) if current_counts is not None else 0.0
        return min(candidates, key=lambda c: (abs(c - ref), c))

    def to_counts(self, deg: float, current_counts: int | None = None) -> int:
        physical = self.target_degrees(deg, current_counts)
        return self.zero_counts + round(physical * self.counts_per_degree)


def normalize_180(deg: float) -> float:
    """An angle in (-180, 180]."""
    out = math.fmod(deg, 360.0)
    if out > 180.0:
        out -= 360.0
    elif out <= -180.0:
        out += 360.0
    return out
