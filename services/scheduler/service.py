"""The scheduler's shell: bus subscriptions in, one worker thread feeding the pure core, publishes out.

Bus handlers run on paho's network thread and only enqueue; the worker owns the core and waits on the
queue with the core's next deadline as the timeout, so timers fire without a polling tick.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any

from fgc_common.bus import Bus, Event, RawMessage
from fgc_common.clock import unix_ms
from fgc_common.config import ServiceConfig
from fgc_common.liveness import Pulse
from fgc_common.registry import ErrorCode, EventType
from fgc_common.schemas import MAX_PAYLOAD_BYTES, InvalidMessage, loads_strict

from .config import SchedulerSettings
from .core import SchedulerCore
from .messages import (
    CameraStatus,
    Connected,
    ControlRequest,
    ErrorOut,
    FrameArrived,
    Input,
    MotorEvent,
    Publish,
    RestoreState,
    TimerFired,
    telemetry_from_data,
)

log = logging.getLogger("fgc.scheduler.service")

CONTROL = EventType.CONTROL_SET
STATE = EventType.SCHEDULER_STATE
_STOP = object()
BEAT_S = 1.0  # the worker wakes at least this often to beat its pulse (the core sees no tick)


class SchedulerService:
    def __init__(self, cfg: ServiceConfig[SchedulerSettings]):
        self.cfg = cfg
        self.core = SchedulerCore(cfg.service.core_config())
        self.bus = Bus(cfg.broker, cfg.rig.name, "scheduler", config_digest=cfg.digest)
        self._queue: queue.Queue[Any] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._camera_labels: set[str] = set()
        self.pulse = Pulse()  # beaten by the worker

    # ---- life ----------------------------------------------------------------------------------
    def start(self) -> None:
        b = self.bus
        b.subscribe_event(EventType.MOTOR_TELEMETRY, lambda ev: self._put(telemetry_from_data(ev.data)))
        b.subscribe_event(EventType.MOTOR_EVENT, self._on_motor_event)
        b.subscribe_event(
            EventType.CAMERA_FRAME, lambda ev: self._put(FrameArrived(ev.data["capture_id"], ev.data["label"]))
        )
        b.subscribe_event(EventType.CAMERA_STATUS, self._on_camera_status)
        # the camera-service's last will says nothing about each camera's retained status: when the
        # service itself goes offline, every camera it announced is gone too
        b.subscribe_event(EventType.SERVICE_STATUS, self._on_camera_service_status, service="camera_service")
        # raw, so that an invalid request is answered on control/result too, not only with fgc.error
        b.subscribe_raw(b.topic(CONTROL), self._on_control_raw, qos=1)
        b.subscribe_raw(b.topic(STATE), self._on_state_raw, qos=1)
        b.on_connect_hooks.append(lambda: self._put(Connected()))
        self._thread = threading.Thread(target=self._run, name="scheduler-core", daemon=True)
        self._thread.start()
        b.start()

    def stop(self) -> None:
        self._queue.put(_STOP)
        if self._thread is not None:
            self._thread.join(5.0)
        self.bus.stop()

    def _put(self, item: Input) -> None:
        self._queue.put(item)

    # ---- bus handlers (network thread) ------------------------------------------------------------
    def _on_camera_status(self, ev: Event) -> None:
        self._camera_labels.add(ev.data["label"])
        self._put(CameraStatus(ev.data["label"], ev.data["online"]))

    def _on_camera_service_status(self, ev: Event) -> None:
        if ev.data["state"] == "offline":
            for label in sorted(self._camera_labels):
                self._put(CameraStatus(label, False))

    def _on_motor_event(self, ev: Event) -> None:
        d = ev.data
        self._put(MotorEvent(d["kind"], d.get("command_id"), d.get("reason")))

    def _parse(self, msg: RawMessage, event_type: str) -> dict | None:
        """The validated envelope, or None after an fgc.error (the bus's checks, for a raw subscription)."""
        try:
            env = self.bus.schemas.parse(msg.payload, MAX_PAYLOAD_BYTES)
            if env["type"] != event_type:
                raise InvalidMessage(
                    ErrorCode.INPUT_UNEXPECTED_TYPE,
                    f"type {env['type']!r} not accepted on {msg.topic} (expected {event_type!r})",
                )
        except InvalidMessage as exc:
            log.warning("rejected message on %s: %s", msg.topic, exc)
            self.bus.error(exc.code, str(exc), topic=msg.topic, input=msg.payload)
            return None
        return env

    def _on_control_raw(self, msg: RawMessage) -> None:
        env = self._parse(msg, CONTROL)
        if env is None:
            self._answer_invalid(msg.payload)
            return
        self._put(ControlRequest(env["id"], env["data"]))

    def _answer_invalid(self, payload: bytes) -> None:
        """A request that failed validation still gets a rejected result when it can be correlated."""
        if len(payload) > MAX_PAYLOAD_BYTES:
            return
        try:
            env = loads_strict(payload)
        except (ValueError, UnicodeDecodeError):
            return
        if not isinstance(env, dict) or env.get("type") != CONTROL:
            return
        rid = env.get("id")
        data = env.get("data") if isinstance(env.get("data"), dict) else {}
        corr = data.get("correlation_id")
        corr = corr if isinstance(corr, str) and 0 < len(corr) <= 64 else rid
        if not isinstance(corr, str) or not 0 < len(corr) <= 64:
            return
        result: dict[str, Any] = {
            "correlation_id": corr,
            "accepted": False,
            "reason": "request does not match fgc.control.set.v1 (see the fgc.error event)",
        }
        if isinstance(rid, str) and 0 < len(rid) <= 64:
            result["request_id"] = rid
        self.bus.publish(EventType.CONTROL_RESULT, result)

    def _on_state_raw(self, msg: RawMessage) -> None:
        # only the retained copy found at (re)connect matters; live copies are the echo of our own publishes.
        # The topic is the proof of origin: the broker's ACL lets only the scheduler's user write it
        # (docs/security.md); the envelope's `source` is a string anyone could have written.
        if not msg.retain or not msg.payload:
            return
        env = self._parse(msg, STATE)
        if env is None:
            return
        self._put(RestoreState(env["data"]))

    # ---- the worker --------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            self.pulse.beat()
            deadline = self.core.next_deadline()
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                item: Any = TimerFired()  # a due timer goes before a backlog of telemetry
            else:
                try:
                    item = self._queue.get(timeout=BEAT_S if deadline is None else min(deadline - now, BEAT_S))
                except queue.Empty:
                    continue  # the top of the loop fires the timer once it is due
            if item is _STOP:
                return
            try:
                outputs = self.core.handle(item, time.monotonic(), unix_ms())
            except Exception as exc:  # a core bug must not stop the scheduler; report it
                log.exception("core failed on %r", item)
                self.bus.error(ErrorCode.SCHEDULER_INTERNAL, f"{type(exc).__name__}: {exc}", input=repr(item))
                continue
            for out in outputs:
                self._emit(out)

    def _emit(self, out: Publish | ErrorOut) -> None:
        try:
            if isinstance(out, ErrorOut):
                self.bus.error(out.code, out.message, **out.fields)
            else:
                self.bus.publish(out.event_type, out.data)
        except Exception:
            log.exception("could not publish %r", out)


def build(cfg: ServiceConfig[SchedulerSettings]) -> SchedulerService:
    return SchedulerService(cfg)
