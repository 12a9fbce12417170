"""The operator's control exchange, written once: the control codes, request builders that hold to the
fgc.control.set.v1 bounds (generated into that schema from here), and one correlated request/answer
client. `fgc control`, the dashboard and the scheduler use it; none spells a code or a bound itself.

A request goes out on control/set with a correlation id; the answer is the fgc.control.result.v1 that
echoes it (accepted, or the reason). MQTT orders messages per topic only, so answers are matched by
that id, never by arrival order.
"""

from __future__ import annotations

import logging
import threading
import uuid
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

from .bus_base import BusBase, Event
from .registry import EventType
from .schemas import InvalidMessage, store

log = logging.getLogger("fgc.common.control")


class ControlCode(IntEnum):
    """What the scheduler does when capturing (the `control_code` of a request and of its state)."""

    SCAN = 0  # ping-pong through the scan grid
    POINT = 1  # yaw to target_hdg, pitch held


HEADING_MIN, HEADING_MAX = 0.0, 360.0  # a heading is in [0, 360)
MAX_INTERVAL_S = 86400.0  # interval_s is in (0, one day]
CORRELATION_MAX = 64  # characters of a correlation id
FIELDS = ("control_code", "target_hdg", "active", "interval_s")  # what the scheduler acts on


class RequestError(ValueError):
    """A request refused before it was sent: str(exc) says why (the schema's words)."""


def check(request: dict[str, Any]) -> dict[str, Any]:
    """The request if fgc.control.set.v1 takes it strictly (no field the schema does not name), else RequestError."""
    try:
        store().validate_data(EventType.CONTROL_SET, request, strict=True)
    except InvalidMessage as exc:
        raise RequestError(str(exc)) from None
    return request


def scan() -> dict[str, Any]:
    return {"control_code": int(ControlCode.SCAN)}


def point(heading: float) -> dict[str, Any]:
    return check({"control_code": int(ControlCode.POINT), "target_hdg": float(heading)})


def pause() -> dict[str, Any]:
    return {"active": False}


def resume() -> dict[str, Any]:
    return {"active": True}


def interval(seconds: float) -> dict[str, Any]:
    return check({"interval_s": float(seconds)})


def schema_bounds(schema: dict[str, Any]) -> dict[str, Any]:
    """fgc.control.set.v1 with the codes and bounds of this module (`make generate` writes it)."""
    props = schema["properties"]
    props["control_code"] = {
        "enum": [int(c) for c in ControlCode],
        "description": ", ".join(f"{int(c)} = {c.name.lower()}" for c in ControlCode),
    }
    props["target_hdg"] = {"type": "number", "minimum": HEADING_MIN, "exclusiveMaximum": HEADING_MAX}
    props["interval_s"] = {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_INTERVAL_S}
    props["correlation_id"] = {"type": "string", "minLength": 1, "maxLength": CORRELATION_MAX}
    return schema


class ControlUnavailable(Exception):
    """The request could not be sent (no broker connection) or got no answer in time."""


@dataclass
class _Pending:
    done: threading.Event = field(default_factory=threading.Event)
    result: dict[str, Any] | None = None


class ControlClient:
    """Sends control requests on a bus that may publish control/set and waits for the answer to each.

    Wiring only in the constructor (the result subscription); the caller starts and stops the bus.
    Safe for concurrent callers: each waits for its own correlation id.
    """

    def __init__(self, bus: BusBase, timeout_s: float, *, prefix: str = "ctl"):
        self.bus = bus
        self.timeout_s = timeout_s
        self.prefix = prefix
        self._pending: dict[str, _Pending] = {}
        self._lock = threading.Lock()
        bus.subscribe_event(EventType.CONTROL_RESULT, self._on_result)

    def _on_result(self, ev: Event) -> None:
        with self._lock:
            waiting = self._pending.get(str(ev.data.get("correlation_id")))
        if waiting is not None:
            waiting.result = ev.data
            waiting.done.set()

    def send(self, request: dict[str, Any], user: str = "") -> dict[str, Any]:
        """Publish one request (a correlation id added unless it has one); return the answer: accepted or why.

        RequestError when the schema refuses it (nothing sent); ControlUnavailable when it could not be
        sent or nobody answered within timeout_s."""
        check(request)  # as given: an empty request is refused, not made valid by the id added below
        if "correlation_id" not in request:  # an operator's own id (`fgc control raw`) is kept
            request = check({"correlation_id": f"{self.prefix}-{uuid.uuid4().hex[:16]}", **request})
        correlation_id = str(request["correlation_id"])
        if not self.bus.connected.is_set():
            raise ControlUnavailable("not connected to the broker; nothing was sent")
        waiting = _Pending()
        with self._lock:
            self._pending[correlation_id] = waiting
        try:
            info = self.bus.publish(EventType.CONTROL_SET, request, wait_s=self.timeout_s)
            if not info.is_published():
                raise ControlUnavailable("the broker did not acknowledge the request in time")
            log.info("control %s sent by %s: %s", correlation_id, user or self.bus.service, request)
            if not waiting.done.wait(self.timeout_s):
                raise ControlUnavailable(
                    f"no answer on {self.bus.topic(EventType.CONTROL_RESULT)} within {self.timeout_s:g} s: "
                    f"is the scheduler of rig {self.bus.rig!r} running?"
                )
        finally:
            with self._lock:
                self._pending.pop(correlation_id, None)
        assert waiting.result is not None
        return waiting.result
