"""The scheduler's shell: bus subscriptions in, one worker thread feeding the pure core, publishes out.

Bus handlers run on paho's network thread and only enqueue; the worker owns the core and waits on the
queue with the core's next deadline as the timeout, so timers fire without a polling tick.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from fgc_common import registry
from fgc_common.bus import Bus, Event, RawMessage, Rejection
from fgc_common.bus_base import BusBase
from fgc_common.clock import unix_ms
from fgc_common.config import ServiceConfig
from fgc_common.envelope import new_id
from fgc_common.liveness import Pulse
from fgc_common.registry import ErrorCode, EventType, kind
from fgc_common.schemas import InvalidMessage, instant_ms

from .config import SchedulerSettings
from .control import invalid_request_result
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
    Telemetry,
    TimerFired,
    telemetry_from_data,
)

log = logging.getLogger("fgc.scheduler.service")

CONTROL_MAX_AGE_MS = (kind(EventType.CONTROL_SET).expiry_s or 0) * 1000
UPLINK_ONLY_FIELDS = frozenset({"correlation_id", "uplink_active"})


def _envelope_ms(env: dict[str, Any]) -> int:
    try:
        return instant_ms(env["time"])
    except (InvalidMessage, KeyError):
        return 0


_STOP = object()
MAX_CAMERAS = registry.MAX_CAMERAS  # labels tracked: a flood of invented labels cannot grow the state
QUEUE_MAX = 10_000  # inputs waiting for the core; beyond it telemetry is dropped (the next sample supersedes it)
BEAT_S = 1.0  # the worker wakes at least this often to beat its pulse (the core sees no tick)


class SchedulerService:
    """threaded=False (tests): no worker thread; each input is handled on the thread that delivers it
    and due timers fire on the next input or on fire_due(), against the injected clock."""

    def __init__(
        self,
        cfg: ServiceConfig[SchedulerSettings],
        *,
        bus: BusBase | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_ms: Callable[[], int] = unix_ms,
        threaded: bool = True,
        new_id: Callable[[], str] = new_id,
    ):
        self.cfg = cfg
        self.core = SchedulerCore(cfg.service, new_id=new_id)
        self.bus = bus or Bus(cfg.broker, cfg.rig.name, "scheduler", config_digest=cfg.digest)
        self.clock, self.wall_ms = clock, wall_ms
        self.threaded = threaded
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=QUEUE_MAX)
        self._inline = threading.Lock()  # threaded=False: one input at a time, whoever delivers it
        self._thread: threading.Thread | None = None
        self._camera_labels: set[str] = set()
        self.dropped_telemetry = 0
        self.pulse = Pulse()  # beaten by the worker

    # ---- life ----------------------------------------------------------------------------------
    def start(self) -> None:
        self.subscribe()
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="scheduler-core", daemon=True)
            self._thread.start()
        self.bus.start()

    def subscribe(self) -> None:
        """Wire every bus handler (start() calls it; the fuzz tests drive the handlers without a broker)."""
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
        # an invalid request is answered on control/result too (on_invalid), not only with fgc.error
        b.subscribe_event(EventType.CONTROL_SET, self._on_control, on_invalid=self._on_invalid_control)
        # only the retained copy found at (re)connect matters; live copies are the echo of our own publishes
        b.subscribe_event(EventType.SCHEDULER_STATE, self._on_state, retained_only=True)
        b.on_connect_hooks.append(lambda: self._put(Connected()))

    def stop(self) -> None:
        self._queue.put(_STOP)
        if self._thread is not None:
            self._thread.join(5.0)
        self.bus.stop()

    def _put(self, item: Input) -> None:
        if not self.threaded:
            with self._inline:
                self._fire_due_locked()
                self._handle(item)
            return
        if isinstance(item, Telemetry):
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                self.dropped_telemetry += 1
                if self.dropped_telemetry in (1, 100) or self.dropped_telemetry % 10_000 == 0:
                    log.warning("core input queue full: %d telemetry samples dropped", self.dropped_telemetry)
            return
        self._queue.put(item)  # everything else waits for room (back-pressure on the network thread)

    def fire_due(self) -> None:
        """threaded=False: fire the core's timer if its deadline has passed on the injected clock."""
        with self._inline:
            self._fire_due_locked()

    def _fire_due_locked(self) -> None:
        deadline = self.core.next_deadline()
        if deadline is not None and self.clock() >= deadline:
            self._handle(TimerFired())

    # ---- bus handlers (network thread) ------------------------------------------------------------
    def _on_camera_status(self, ev: Event) -> None:
        label = ev.data["label"]
        if label not in self._camera_labels and len(self._camera_labels) >= MAX_CAMERAS:
            self.bus.error(
                ErrorCode.SCHEDULER_TOO_MANY_CAMERAS,
                f"camera status for {label!r} ignored: {MAX_CAMERAS} cameras are tracked already",
                topic=ev.topic,
            )
            return
        self._camera_labels.add(label)
        self._put(CameraStatus(label, ev.data["online"], bool(ev.data.get("spool_full", False))))

    def _on_camera_service_status(self, ev: Event) -> None:
        if ev.data["state"] == "offline":
            for label in sorted(self._camera_labels):
                self._put(CameraStatus(label, False))

    def _on_motor_event(self, ev: Event) -> None:
        d = ev.data
        self._put(MotorEvent(d["kind"], d.get("command_id"), d.get("reason"), d.get("cause")))

    def _on_control(self, ev: Event) -> None:
        if set(ev.data) <= UPLINK_ONLY_FIELDS and "uplink_active" in ev.data:
            return  # the uplink's request: it answers (docs/fleet.md)
        # control requests expire (a site operator's, delayed by a bridge that was down): not run late
        age_ms = self.wall_ms() - _envelope_ms(ev.envelope)
        if CONTROL_MAX_AGE_MS and age_ms > CONTROL_MAX_AGE_MS:
            limit_s = CONTROL_MAX_AGE_MS / 1000
            message = f"control request {ev.id!r} expired: sent {age_ms / 1000:.1f} s ago (limit {limit_s:g} s)"
            log.warning("refused: %s", message)
            self.bus.error(ErrorCode.INPUT_EXPIRED, message, topic=ev.topic, input=ev.payload)
            corr = ev.data.get("correlation_id") or ev.id
            self.bus.publish(
                EventType.CONTROL_RESULT,
                {"correlation_id": corr, "request_id": ev.id, "accepted": False, "reason": message[:512]},
            )
            return
        self._put(ControlRequest(ev.id, ev.data))

    def _on_invalid_control(self, rejection: Rejection, msg: RawMessage) -> None:
        """A request that failed validation still gets a rejected result when it can be correlated
        (not a retained copy: that is stale, and was answered when it was live)."""
        if msg.retain:
            return
        result = invalid_request_result(rejection.document, EventType.CONTROL_SET)
        if result is not None:
            self.bus.publish(EventType.CONTROL_RESULT, result)

    def _on_state(self, ev: Event) -> None:
        # only the retained copy found at (re)connect matters (the subscription takes retained copies only).
        # The topic is the proof of origin: the broker's ACL lets only the scheduler's user write it
        # (docs/security.md); the envelope's `source` is a string anyone could have written.
        self._put(RestoreState(ev.data))

    # ---- the worker --------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            self.pulse.beat()
            deadline = self.core.next_deadline()
            now = self.clock()
            if deadline is not None and now >= deadline:
                item: Any = TimerFired()  # a due timer goes before a backlog of telemetry
            else:
                try:
                    item = self._queue.get(timeout=BEAT_S if deadline is None else min(deadline - now, BEAT_S))
                except queue.Empty:
                    continue  # the top of the loop fires the timer once it is due
            if item is _STOP:
                return
            self._handle(item)

    def _handle(self, item: Input) -> None:
        try:
            outputs = self.core.handle(item, self.clock(), self.wall_ms())
        except Exception as exc:  # a core bug must not stop the scheduler; report it
            log.exception("core failed on %r", item)
            self.bus.error(ErrorCode.SCHEDULER_INTERNAL, f"{type(exc).__name__}: {exc}", input=repr(item))
            return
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


def build(cfg: ServiceConfig[SchedulerSettings], bus: BusBase | None = None) -> SchedulerService:
    return SchedulerService(cfg, bus=bus)
