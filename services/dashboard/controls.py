"""Operator controls: publish fgc.control.set.v1 with a correlation id on the control connection and wait
for the scheduler's fgc.control.result.v1 echoing it — the same exchange `fgc control` makes."""

from __future__ import annotations

import logging
import threading
import uuid
from dataclasses import dataclass, field
from typing import Any

from fgc_common.bus import Bus, Event
from fgc_common.registry import EventType

log = logging.getLogger("fgc.dashboard.controls")


class ControlUnavailable(Exception):
    """The request could not be sent (no broker connection) or got no answer in time."""


@dataclass
class _Pending:
    done: threading.Event = field(default_factory=threading.Event)
    result: dict[str, Any] | None = None


class ControlClient:
    def __init__(self, bus: Bus, timeout_s: float):
        self.bus = bus
        self.timeout_s = timeout_s
        self._pending: dict[str, _Pending] = {}
        self._lock = threading.Lock()
        bus.subscribe_event(EventType.CONTROL_RESULT, self._on_result)

    def start(self) -> None:
        self.bus.start(wait_s=None)

    def stop(self) -> None:
        self.bus.stop()

    def _on_result(self, ev: Event) -> None:
        with self._lock:
            waiting = self._pending.get(str(ev.data.get("correlation_id")))
        if waiting is not None:
            waiting.result = ev.data
            waiting.done.set()

    def send(self, request: dict[str, Any], user: str) -> dict[str, Any]:
        """Publish one control request and return the scheduler's answer (accepted or the reason)."""
        if not self.bus.connected.is_set():
            raise ControlUnavailable("not connected to the broker; nothing was sent")
        correlation_id = f"dash-{uuid.uuid4().hex[:16]}"
        waiting = _Pending()
        with self._lock:
            self._pending[correlation_id] = waiting
        try:
            info = self.bus.publish(
                EventType.CONTROL_SET, {"correlation_id": correlation_id, **request}, wait_s=self.timeout_s
            )
            if not info.is_published():
                raise ControlUnavailable("the broker did not acknowledge the request in time")
            log.info("control %s sent by %s: %s", correlation_id, user, request)
            if not waiting.done.wait(self.timeout_s):
                raise ControlUnavailable(f"no control/result within {self.timeout_s:g} s — is the scheduler running?")
        finally:
            with self._lock:
                self._pending.pop(correlation_id, None)
        assert waiting.result is not None
        return waiting.result
