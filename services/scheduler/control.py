"""Semantic checks of an operator control request and heading -> yaw geometry. Pure code.

The bus has already checked the request against fgc.control.set.v1; this repeats the type checks (the
core must be safe when fed directly) and adds what a schema cannot know: the yaw limits, whether a
heading is known for control code 1, and that the request asks for anything at all. A request is
validated as a whole before any of it is applied, so a rejected request changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from fgc_common.control import CORRELATION_MAX, FIELDS, HEADING_MAX, HEADING_MIN, MAX_INTERVAL_S, ControlCode

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)


class Rejected(ValueError):
    """A control request refused; str(exc) is the reason sent back on control/result."""


def wrap180(deg: float) -> float:
    """An angle difference folded into [-180, 180)."""
    return (deg + 180.0) % 360.0 - 180.0


def heading_to_yaw(hdg: float, limits: tuple[float, float], current: float | None = None) -> float | None:
    """The yaw angle in limits equivalent to hdg modulo 360, nearest to current (or to 0); None if none."""
    lo, hi = limits
    eps = 1e-9
    candidates = [hdg + 360.0 * k for k in range(-4, 5) if lo - eps <= hdg + 360.0 * k <= hi + eps]
    if not candidates:
        return None
    ref = 0.0 if current is None else current
    return min(candidates, key=lambda y: (abs(y - ref), y))


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def correlation_of(request_id: str, data: Mapping[str, Any]) -> str:
    cid = data.get("correlation_id") if isinstance(data, Mapping) else None
    if isinstance(cid, str) and 0 < len(cid) <= CORRELATION_MAX:
        return cid
    return request_id


def check_request(data: Any, *, known_target_hdg: float | None, yaw_limits: tuple[float, float]) -> dict[str, Any]:
    """The changes a request asks for (only the known fields it carries), or Rejected with the reason."""
    if not isinstance(data, Mapping):
        raise Rejected("request data is not an object")
    changes = {k: data[k] for k in FIELDS if k in data}
    if not changes:
        unknown = sorted(k for k in data if k != "correlation_id")
        extra = f" (unknown fields: {', '.join(unknown)})" if unknown else ""
        raise Rejected(f"empty request: none of {', '.join(FIELDS)} given{extra}")
    if "control_code" in changes:
        code = changes["control_code"]
        if isinstance(code, bool) or not isinstance(code, int) or code not in set(ControlCode):
            raise Rejected(f"unknown control code {code!r} (0 = scan grid, 1 = point at target_hdg)")
    if "target_hdg" in changes:
        hdg = changes["target_hdg"]
        if not _is_number(hdg) or not HEADING_MIN <= hdg < HEADING_MAX:
            raise Rejected(f"target_hdg {hdg!r} out of range: a heading is a finite number in [0, 360)")
        if heading_to_yaw(float(hdg), yaw_limits) is None:
            raise Rejected(f"target_hdg {hdg} outside the yaw limits [{yaw_limits[0]}, {yaw_limits[1]}] deg")
        changes["target_hdg"] = float(hdg)
    if "active" in changes and not isinstance(changes["active"], bool):
        raise Rejected(f"active must be true or false (got {changes['active']!r})")
    if "interval_s" in changes:
        iv = changes["interval_s"]
        if not _is_number(iv) or not 0.0 < iv <= MAX_INTERVAL_S:
            raise Rejected(f"interval_s {iv!r} out of range: (0, {MAX_INTERVAL_S:g}] seconds")
        changes["interval_s"] = float(iv)
    if changes.get("control_code") == ControlCode.POINT and "target_hdg" not in changes and known_target_hdg is None:
        raise Rejected("control code 1 needs a target_hdg and none is known yet")
    return changes


def _usable_id(value: Any) -> bool:
    return isinstance(value, str) and 0 < len(value) <= CORRELATION_MAX


def invalid_request_result(document: Mapping[str, Any] | None, event_type: str) -> dict[str, Any] | None:
    """The rejected fgc.control.result.v1 data for a request the bus refused (it already sent the
    fgc.error), or None when it cannot be correlated: not a control envelope, or no usable id.

    `document` is the refused payload as decoded by the bus (None when it was not a JSON object).
    """
    if document is None or document.get("type") != event_type:
        return None
    request_id = document.get("id")
    data = document.get("data")
    corr = data.get("correlation_id") if isinstance(data, Mapping) else None
    if not _usable_id(corr):
        corr = request_id
    if not _usable_id(corr):
        return None
    result: dict[str, Any] = {
        "correlation_id": corr,
        "accepted": False,
        "reason": f"request does not match {event_type} (see the fgc.error event)",
    }
    if _usable_id(request_id):
        result["request_id"] = request_id
    return result
