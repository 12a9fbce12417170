"""Remote operation: a control request to one rig or a chosen set, through the central broker (each
operator account its own broker user, which the broker's ACL lets write only its rigs' control topics)
and each rig's bridge; each rig's fgc.control.result.v1 (echoing the correlation id) is its answer.

Requests expire (the registry's expiry for control/set, 60 s): published with that MQTT v5 message
expiry, so the central broker drops one a rig's bridge does not take in time, and the rig's scheduler
refuses one older than that (input.expired). A request no answer came for is reported as such, and
once its expiry has passed as "expired: not executed" — never as silently pending.
"""

from __future__ import annotations

import json
import logging
import threading
import uuid
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from fgc_common.bus import Bus
from fgc_common.clock import rfc3339_ms, unix_ms
from fgc_common.envelope import make_envelope
from fgc_common.registry import EventType, kind
from fgc_common.schemas import MAX_PAYLOAD_BYTES, InvalidMessage

from .config import OperatorAccount

log = logging.getLogger("fgc.site_dashboard.controls")

EXPIRY_S = kind(EventType.CONTROL_SET).expiry_s or 60
KEEP_REQUESTS = 200
SERVICE = "site_dashboard"  # the envelope's source: fgc/<rig>/site_dashboard


class ControlError(Exception):
    """The request itself is wrong (an action the schema refuses); nothing was sent."""


@dataclass
class RigRequest:
    rig: str
    correlation_id: str
    sent_ms: int | None = None
    status: str = "pending"  # pending | accepted | rejected | refused | unsent | no_answer | expired
    reason: str | None = None
    applied: dict[str, Any] | None = None
    answered_ms: int | None = None
    done: threading.Event = field(default_factory=threading.Event)

    def view(self, now_ms: int) -> dict[str, Any]:
        status = self.status
        if status == "no_answer" and self.sent_ms is not None and now_ms - self.sent_ms > EXPIRY_S * 1000:
            status = "expired"
        reason = self.reason
        if status == "expired":
            reason = f"no answer from {self.rig} within the request's {EXPIRY_S} s expiry: it is never executed later"
        elif status == "no_answer" and self.sent_ms is not None:
            reason = (
                f"no answer yet from {self.rig}; the request expires at "
                f"{rfc3339_ms(self.sent_ms + EXPIRY_S * 1000)} and is never executed after that"
            )
        return {
            "rig": self.rig,
            "correlation_id": self.correlation_id,
            "status": status,
            "reason": reason,
            "applied": self.applied,
            "sent_ms": self.sent_ms,
            "answered_ms": self.answered_ms,
            "expires_ms": None if self.sent_ms is None else self.sent_ms + EXPIRY_S * 1000,
        }


@dataclass
class Request:
    id: str
    account: str
    data: dict[str, Any]
    at_ms: int
    rigs: list[RigRequest]

    def view(self, now_ms: int) -> dict[str, Any]:
        return {
            "id": self.id,
            "account": self.account,
            "request": self.data,
            "at_ms": self.at_ms,
            "results": [r.view(now_ms) for r in self.rigs],
        }


def request_data(action: str, heading: float | None = None, seconds: float | None = None) -> dict[str, Any]:
    """The fgc.control.set.v1 data of one action (fgc control's vocabulary)."""
    if action == "scan":
        return {"control_code": 0}
    if action == "point":
        if heading is None:
            raise ControlError("point needs a heading")
        return {"control_code": 1, "target_hdg": heading}
    if action == "pause":
        return {"active": False}
    if action == "resume":
        return {"active": True}
    if action == "interval":
        if seconds is None:
            raise ControlError("interval needs seconds")
        return {"interval_s": seconds}
    raise ControlError(f"unknown action {action!r}")


class Controls:
    def __init__(self, buses: dict[str, Bus], timeout_s: float, clock: Callable[[], int] = unix_ms):
        self.buses = buses  # account name -> its own connection to the central broker
        self.timeout_s = timeout_s
        self.clock = clock
        self._by_corr: dict[str, RigRequest] = {}
        self.requests: OrderedDict[str, Request] = OrderedDict()
        self._lock = threading.Lock()
        self._seq = 0

    def start(self) -> None:
        for bus in self.buses.values():
            bus.start(wait_s=None)

    def stop(self) -> None:
        for bus in self.buses.values():
            bus.stop()

    def on_result(self, rig: str, data: dict[str, Any]) -> None:
        """A control/result from the central broker (the viewer connection sees every rig's)."""
        with self._lock:
            rr = self._by_corr.get(str(data.get("correlation_id")))
            if rr is None or rr.rig != rig:
                return  # not ours, or another rig answering with our id: ignored
            rr.status = "accepted" if data.get("accepted") else "rejected"
            rr.reason = data.get("reason")
            rr.applied = data.get("applied")
            rr.answered_ms = self.clock()
        rr.done.set()

    def send(self, account: OperatorAccount, rigs: list[str], data: dict[str, Any]) -> Request:
        """One request to each rig; waits (up to timeout_s in all) for the answers."""
        now = self.clock()
        req = Request(f"req-{uuid.uuid4().hex[:12]}", account.name, dict(data), now, [])
        bus = self.buses.get(account.name)
        for rig in dict.fromkeys(rigs):
            rr = RigRequest(rig, f"site-{uuid.uuid4().hex[:16]}")
            req.rigs.append(rr)
            if not account.may_steer(rig):
                rr.status, rr.reason = "refused", f"account {account.name!r} may not steer {rig} (viewer only)"
                rr.done.set()
                continue
            if bus is None or not bus.connected.is_set():
                rr.status, rr.reason = "unsent", "not connected to the central broker; nothing was sent"
                rr.done.set()
                continue
            self._publish(bus, rr, data)
        with self._lock:
            self.requests[req.id] = req
            while len(self.requests) > KEEP_REQUESTS:
                _, old = self.requests.popitem(last=False)
                for r in old.rigs:
                    self._by_corr.pop(r.correlation_id, None)
        deadline = now + int(self.timeout_s * 1000)
        for rr in req.rigs:
            left = max(0.0, (deadline - self.clock()) / 1000)
            if not rr.done.wait(left):
                with self._lock:
                    if rr.status == "pending":
                        rr.status = "no_answer"
        return req

    def _publish(self, bus: Bus, rr: RigRequest, data: dict[str, Any]) -> None:
        with self._lock:
            self._seq += 1
            seq = self._seq
            self._by_corr[rr.correlation_id] = rr
        env = make_envelope(
            f"fgc/{rr.rig}/{SERVICE}", EventType.CONTROL_SET, {"correlation_id": rr.correlation_id, **data}, seq
        )
        payload = json.dumps(env, separators=(",", ":")).encode()
        try:
            bus.schemas.parse(payload, MAX_PAYLOAD_BYTES)  # the same check every consumer makes
        except InvalidMessage as exc:
            raise ControlError(str(exc)) from None
        rr.sent_ms = self.clock()
        info = bus.publish_raw(
            kind(EventType.CONTROL_SET).topic_for(rr.rig),
            payload,
            qos=1,
            wait_s=min(self.timeout_s, 5.0),
            expiry_s=EXPIRY_S,
        )
        if not info.is_published():
            rr.status, rr.reason = "unsent", "the central broker did not acknowledge the request"
            rr.done.set()
        log.info("control %s to %s by %s: %s", rr.correlation_id, rr.rig, bus.client_id, data)

    def recent(self, limit: int = 20) -> list[dict[str, Any]]:
        now = self.clock()
        with self._lock:
            reqs = list(self.requests.values())[-limit:]
            return [r.view(now) for r in reversed(reqs)]
