"""Operator controls: the dashboard's control connection sends through fgc_common.control, the same
correlated exchange `fgc control` makes (one client, one set of bounds)."""

from __future__ import annotations

from fgc_common.control import ControlClient, ControlUnavailable, RequestError

__all__ = ["ControlClient", "ControlUnavailable", "RequestError"]
