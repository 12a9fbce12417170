"""What the scheduler takes from its own retained state at start, checked against the current config. Pure."""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fgc_common.control import HEADING_MAX, HEADING_MIN, MAX_INTERVAL_S, ControlCode

from .control import heading_to_yaw

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

log = logging.getLogger("fgc.scheduler.restore")


@dataclass(frozen=True)
class Restored:
    control_code: int
    grid_index: int
    grid_direction: int
    active: bool
    interval_s: float
    target_hdg: float | None
    captures_total: int
    last_capture: dict[str, Any] | None


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_retained(d: Mapping[str, Any], grid_size: int, yaw_limits: tuple[float, float]) -> Restored | None:
    """The resumable settings, or None when the state is unusable (the caller starts from config)."""
    try:
        code, index, direction = d["control_code"], d["grid_index"], d["grid_direction"]
        active, interval, hdg = d["active"], d["interval_s"], d.get("target_hdg")
    except (KeyError, TypeError):
        return None
    if code not in set(ControlCode) or isinstance(code, bool) or not isinstance(index, int) or isinstance(index, bool):
        return None
    if direction not in (1, -1) or isinstance(direction, bool) or not isinstance(active, bool):
        return None
    if not _num(interval) or not 0 < interval <= MAX_INTERVAL_S:
        return None
    if hdg is not None and (
        not _num(hdg) or not HEADING_MIN <= hdg < HEADING_MAX or heading_to_yaw(hdg, yaw_limits) is None
    ):
        hdg = None  # a heading the current limits cannot reach (the config changed)
    if code == ControlCode.POINT and hdg is None:
        return None
    if not 0 <= index < grid_size:
        log.warning("retained grid index %s outside a grid of %d points; starting at 0", index, grid_size)
        index, direction = 0, 1
    total = d.get("captures_total")
    last = d.get("last_capture")
    return Restored(
        code,
        index,
        direction,
        active,
        float(interval),
        None if hdg is None else float(hdg),
        total if isinstance(total, int) and not isinstance(total, bool) and total >= 0 else 0,
        dict(last) if isinstance(last, Mapping) else None,
    )
