"""The capture state machine (move -> settle -> trigger), pure: messages in, publishes out, no I/O.

Time is injected with every input (`now`: monotonic seconds for deadlines, `unix_ms`: wall clock for
the trigger). The shell waits until `next_deadline()` and then feeds TimerFired, so nothing polls.
Every phase change goes through transitions.TRANSITIONS. docs/scheduler.md describes the behaviour.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

from fgc_common.control import ControlCode
from fgc_common.envelope import new_id
from fgc_common.registry import ErrorCode, EventType, MotorRejectCause

from . import control
from .config import SchedulerSettings
from .messages import (
    CameraStatus,
    Connected,
    ControlRequest,
    ErrorOut,
    FrameArrived,
    Input,
    MotorEvent,
    Output,
    Publish,
    RestoreState,
    Telemetry,
    TimerFired,
)
from .restore import parse_retained
from .settle import LinePeriod, window_complete
from .transitions import Phase, Trigger, next_phase

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

log = logging.getLogger("fgc.scheduler.core")

MOTOR_CMD = EventType.MOTOR_CMD
TRIGGER = EventType.CAMERA_TRIGGER
STATE = EventType.SCHEDULER_STATE
RESULT = EventType.CONTROL_RESULT


@dataclass
class Target:
    yaw_deg: float
    pitch_deg: float
    command_id: str
    started_at: float
    grid_index: int | None  # None for a control-code-1 move


@dataclass
class Capture:
    capture_id: str
    pending: set[str]
    triggered_at: float
    unix_ms: int
    yaw_deg: float
    pitch_deg: float
    grid_index: int | None
    lost: set[str] = field(default_factory=set)


class SchedulerCore:
    def __init__(self, cfg: SchedulerSettings, new_id: Callable[[], str] = new_id):
        self.cfg = cfg  # the frozen [scheduler] table itself: one settings model, no mirror of it
        self.grid = cfg.build_grid()
        self._grid_points = [[wp.yaw_deg, wp.pitch_deg] for wp in self.grid.points]  # published: readers draw it
        self._new_id = new_id
        self.phase = Phase.BOOT
        self.control_code = int(cfg.control_code)
        self.target_hdg = cfg.target_hdg
        self.active = cfg.active
        self.interval_s = cfg.interval_s
        self.grid_index = 0
        self.grid_direction = 1
        self.target: Target | None = None
        self.capture: Capture | None = None
        self.cameras_online: set[str] = set()
        self.cameras_known: set[str] = set()  # every label ever reported; none of them online = hold
        self.sample: Telemetry | None = None
        self.captures_total = 0
        self.last_capture: dict[str, Any] | None = None
        self.last_error: str | None = None
        self._sample_at: float | None = None
        self._stale_logged = False
        self._settle_since: float | None = None  # line stamp (ms) of the settle window's first line
        self._line_ms: float | None = None  # stamp of the last line
        self._lines = LinePeriod(cfg.telemetry_gap_s * 1000.0)
        self._cycle_end: float | None = None  # end of the last cycle; None = the next move is due at once
        self._retarget_pending = False  # a mode/heading change came in while triggering
        self._connected_at: float | None = None
        self._deferred: list[ControlRequest] = []
        self._published_state: dict[str, Any] | None = None
        self._now = 0.0
        self._unix_ms = 0
        self._out: list[Output] = []
        # why capture is held, by key ("spool_full:<label>", "motor_link"); empty = not held
        self.holds: dict[str, str] = {}

    # ---- the one entry point --------------------------------------------------------------------
    def handle(self, msg: Input, now: float, unix_ms: int) -> list[Output]:
        self._now, self._unix_ms, self._out = now, unix_ms, []
        handler = self._HANDLERS.get(type(msg))
        if handler is None:
            raise TypeError(f"not a scheduler input: {msg!r}")
        handler(self, msg)
        self._maybe_move()
        self._emit_state()
        return self._out

    def next_deadline(self) -> float | None:
        """Monotonic time at which the shell must feed TimerFired, or None to wait for input only."""
        if self.phase is Phase.BOOT:
            return None if self._connected_at is None else self._connected_at + self.cfg.restore_wait_s
        if self.phase is Phase.IDLE:
            if not self.active or self.sample is None:
                return None
            due = self._now if self._cycle_end is None else self._cycle_end + self.interval_s
            if due <= self._now and not self._telemetry_fresh():
                return None  # due, but waiting for telemetry (the gateway reports link down itself)
            return due
        if self.phase in (Phase.MOVING, Phase.SETTLING):
            assert self.target is not None
            return self.target.started_at + self.cfg.move_timeout_s
        if self.phase is Phase.TRIGGERING:
            assert self.capture is not None
            return self.capture.triggered_at + self.cfg.trigger_timeout_s
        return None

    def state(self) -> dict[str, Any]:
        t = self.target
        return {
            "control_code": self.control_code,
            "active": self.active,
            "phase": self.phase.value,
            "grid_index": self.grid_index,
            "grid_direction": self.grid_direction,
            "grid_size": len(self.grid),
            "grid": self._grid_points,
            "move_timeout_s": self.cfg.move_timeout_s,
            "trigger_timeout_s": self.cfg.trigger_timeout_s,
            "target_hdg": self.target_hdg,
            "interval_s": self.interval_s,
            "target": None
            if t is None
            else {"yaw_deg": t.yaw_deg, "pitch_deg": t.pitch_deg, "command_id": t.command_id},
            "last_capture": self.last_capture,
            "captures_total": self.captures_total,
            "last_error": self.last_error,
            "hold": [self.holds[k] for k in sorted(self.holds)] or None,
        }

    # ---- helpers ----------------------------------------------------------------------------------
    def _go(self, trigger: Trigger) -> None:
        new = next_phase(self.phase, trigger)
        log.debug("%s --%s--> %s", self.phase.value, trigger.value, new.value)
        self.phase = new

    def _publish(self, event_type: str, data: dict[str, Any]) -> None:
        self._out.append(Publish(event_type, data))

    def _error(self, code: str, message: str, **fields: Any) -> None:
        self.last_error = f"{code}: {message}"[:512]
        log.warning("%s: %s", code, message)
        self._out.append(ErrorOut(code, message, {k: v for k, v in fields.items() if v is not None}))

    def _emit_state(self) -> None:
        if self.phase is Phase.BOOT:
            return  # publishing now would overwrite the retained state we are waiting for
        state = self.state()
        if state != self._published_state:
            self._published_state = state
            self._publish(STATE, state)

    def _end_cycle(self) -> None:
        self.target = None
        self._settle_since = None
        self._cycle_end = None if self._retarget_pending else self._now
        self._retarget_pending = False

    def _skip_waypoint(self, target: Target) -> None:
        if target.grid_index is not None and target.grid_index == self.grid_index:
            self.grid_index, self.grid_direction = self.grid.advance(self.grid_index, self.grid_direction)

    def _stop_motor(self) -> None:
        self._publish(MOTOR_CMD, {"command_id": self._new_id(), "action": "stop"})

    # ---- moves ------------------------------------------------------------------------------------
    def _goal(self) -> tuple[float, float, int | None]:
        """(yaw, pitch, grid index or None) of the move the current mode asks for."""
        if self.control_code == ControlCode.SCAN:
            wp = self.grid[self.grid_index]
            return wp.yaw_deg, wp.pitch_deg, self.grid_index
        assert self.target_hdg is not None  # check_request guarantees it for code 1
        current_yaw = self.sample.yaw.degrees if self.sample is not None else None
        yaw = control.heading_to_yaw(self.target_hdg, self.cfg.yaw_limits_deg, current_yaw)
        assert yaw is not None
        # pitch held: where a running move sends it, else where the encoder is
        if self.target is not None:
            pitch = self.target.pitch_deg
        elif self.sample is not None and self.sample.pitch is not None:
            pitch = self.sample.pitch.degrees
        else:
            pitch = 0.0
        return yaw, pitch, None

    def _command_move(self, trigger: Trigger) -> None:
        yaw, pitch, index = self._goal()
        cmd_id = self._new_id()
        self._publish(MOTOR_CMD, {"command_id": cmd_id, "action": "move", "yaw_deg": yaw, "pitch_deg": pitch})
        self.target = Target(yaw, pitch, cmd_id, self._now, index)
        self._settle_since = None
        self._go(trigger)

    def _telemetry_fresh(self) -> bool:
        return self._sample_at is not None and self._now - self._sample_at <= self.cfg.telemetry_stale_s

    # ---- holds: the rig itself pauses capture and resumes it when the reason is gone ----------------
    def _set_hold(self, key: str, reason: str | None) -> None:
        """reason None clears the hold `key`."""
        if reason is None:
            if self.holds.pop(key, None) is not None:
                log.info("hold cleared: %s", key)
            return
        if key not in self.holds:
            self.holds[key] = reason
            self._error(ErrorCode.SCHEDULER_HELD, f"capture held: {reason}; it resumes by itself when that clears")

    def _apply_holds(self) -> None:
        if self.holds and self.phase is Phase.IDLE and self.active:
            self._go(Trigger.HOLD)
        elif self.holds and self.phase in (Phase.MOVING, Phase.SETTLING):
            self._stop_motor()  # stop where it is; the same waypoint is taken when the hold clears
            self.target = None
            self._settle_since = None
            self._cycle_end = None  # the interrupted move is due again at once on release
            self._go(Trigger.HOLD)
        elif not self.holds and self.phase is Phase.HELD:
            self._go(Trigger.RELEASE)  # held from idle: the interval since the last capture still counts
        elif self.phase is Phase.HELD and not self.active:
            self._go(Trigger.RELEASE)  # paused by the operator: idle (paused) says more than held

    def _maybe_move(self) -> None:
        self._apply_holds()
        if self.phase is not Phase.IDLE or not self.active or self.sample is None:
            return
        if self.sample.faulted:
            self._enter_fault()
            return
        if self._cycle_end is not None and self._now < self._cycle_end + self.interval_s:
            return
        if not self._telemetry_fresh():
            assert self._sample_at is not None  # set with every sample, and there is one
            # a move now would be rejected (link down) and skip waypoints one by one: wait instead
            if not self._stale_logged:
                log.warning("move due but no telemetry for %.1fs; waiting for it", self._now - self._sample_at)
                self._stale_logged = True
            return
        self._stale_logged = False
        self._command_move(Trigger.MOVE)

    def _enter_fault(self) -> None:
        self._error(
            ErrorCode.SCHEDULER_MOTOR_FAULT,
            f"motor reports a fault in phase {self.phase.value}; no moves until telemetry shows it cleared",
        )
        self.target = None
        self._settle_since = None
        self._go(Trigger.FAULT)

    # ---- input handlers ---------------------------------------------------------------------------
    def _on_connected(self, msg: Connected) -> None:
        if self.phase is Phase.BOOT and self._connected_at is None:
            self._connected_at = self._now
            if self.cfg.restore_wait_s <= 0:
                self._finish_boot()

    def _on_restore(self, msg: RestoreState) -> None:
        if self.phase is not Phase.BOOT:
            return  # only the state found at start counts; later copies are our own echo
        if not self.cfg.restore_state:
            log.info("retained state ignored (restore_state = false)")
            return
        r = parse_retained(msg.data, len(self.grid), self.cfg.yaw_limits_deg)
        if r is None:
            self._error(
                ErrorCode.SCHEDULER_BAD_RETAINED_STATE, "retained scheduler state unusable; starting from config"
            )
        else:
            self.control_code, self.grid_index, self.grid_direction = r.control_code, r.grid_index, r.grid_direction
            self.active, self.interval_s, self.target_hdg = r.active, r.interval_s, r.target_hdg
            self.captures_total, self.last_capture = r.captures_total, r.last_capture
            log.info(
                "resumed from retained state: code %s, grid index %s/%s dir %+d, active %s",
                r.control_code,
                r.grid_index,
                len(self.grid),
                r.grid_direction,
                r.active,
            )
        self._finish_boot()

    def _finish_boot(self) -> None:
        self._go(Trigger.BOOT_DONE)
        deferred, self._deferred = self._deferred, []
        for req in deferred:
            self._on_control(req)

    def _on_timer(self, msg: TimerFired) -> None:
        deadline = self.next_deadline()
        if deadline is None or self._now < deadline:
            return
        if self.phase is Phase.BOOT:
            log.info("no retained state within %.1fs; starting from config", self.cfg.restore_wait_s)
            self._finish_boot()
        elif self.phase in (Phase.MOVING, Phase.SETTLING):
            self._move_timed_out()
        elif self.phase is Phase.TRIGGERING:
            self._trigger_timed_out()
        # IDLE: _maybe_move() after every input does the due move

    def _on_telemetry(self, t: Telemetry) -> None:
        prev_at, self._sample_at, self.sample = self._sample_at, self._now, t
        # the settle window is judged on the lines' own stamps (settle.py says why)
        line_ms = float(t.line_ms) if t.line_ms is not None else self._now * 1000.0
        prev_line, self._line_ms = self._line_ms, line_ms
        self._lines.observe(line_ms)
        if t.faulted:
            if self.phase in (Phase.MOVING, Phase.SETTLING):
                self._enter_fault()
            return  # IDLE: _maybe_move enters FAULT; TRIGGERING: the capture finishes first
        if self.phase is Phase.FAULT:
            self._go(Trigger.FAULT_CLEARED)
            self._cycle_end = self._now  # retry the same waypoint after an interval
            return
        if self.phase not in (Phase.MOVING, Phase.SETTLING):
            return
        within = self._within(t)
        if self.phase is Phase.MOVING:
            if not within:
                return
            self._settle_since = line_ms
            self._go(Trigger.IN_TOLERANCE)
        elif not within:
            self._settle_since = None
            self._go(Trigger.LEFT_TOLERANCE)
            return
        elif self._telemetry_gap(prev_at, prev_line, line_ms):
            self._settle_since = line_ms  # still-ness is unproven: start again
        assert self._settle_since is not None
        if window_complete(line_ms - self._settle_since, self.cfg.settle_ms, self._lines.period_ms):
            self._trigger(t)

    def _telemetry_gap(self, prev_at: float | None, prev_line: float | None, line_ms: float) -> bool:
        """A gap in telemetry (by receive time or by line stamps) or a line stamped before the last one."""
        gap_s = self.cfg.telemetry_gap_s
        if prev_at is not None and self._now - prev_at > gap_s:
            return True
        return prev_line is not None and not 0 <= line_ms - prev_line <= gap_s * 1000.0

    def _within(self, t: Telemetry) -> bool:
        assert self.target is not None
        tol = self.cfg.settle_tolerance_deg
        if not t.yaw.still or abs(control.wrap180(t.yaw.degrees - self.target.yaw_deg)) > tol:
            return False
        if t.pitch is None:
            return True  # yaw-only firmware: nothing to check on pitch
        return t.pitch.still and abs(t.pitch.degrees - self.target.pitch_deg) <= tol

    def _trigger(self, t: Telemetry) -> None:
        assert self.target is not None
        cid = self._new_id()
        pitch = t.pitch.degrees if t.pitch is not None else self.target.pitch_deg
        data: dict[str, Any] = {
            "capture_id": cid,
            "unix_ms": self._unix_ms,
            "yaw_deg": t.yaw.degrees,
            "pitch_deg": pitch,
            "yaw_counts": t.yaw.counts,
        }
        if t.pitch is not None:
            data["pitch_counts"] = t.pitch.counts
        if self.cameras_online:  # exactly the frames this capture expects: every one is stored or reported
            data["labels"] = sorted(self.cameras_online)
        if self.target.grid_index is not None:
            data["grid_index"] = self.target.grid_index
        self._publish(TRIGGER, data)
        self.capture = Capture(
            cid, set(self.cameras_online), self._now, self._unix_ms, t.yaw.degrees, pitch, self.target.grid_index
        )
        self._go(Trigger.SETTLED)
        if not self.capture.pending:
            log.info("capture %s: no camera known online; counted as taken", cid)
            self._finish_capture(Trigger.CAPTURED)

    def _finish_capture(self, trigger: Trigger) -> None:
        c = self.capture
        assert c is not None and self.target is not None
        self.last_capture = {
            "capture_id": c.capture_id,
            "unix_ms": c.unix_ms,
            "yaw_deg": c.yaw_deg,
            "pitch_deg": c.pitch_deg,
        }
        self.captures_total += 1
        log.info(
            "capture %s taken%s (%d in total)",
            c.capture_id,
            "" if c.grid_index is None else f" at grid index {c.grid_index}",
            self.captures_total,
        )
        self._skip_waypoint(self.target)  # the waypoint is taken: advance
        self.capture = None
        self._go(trigger)
        self._end_cycle()

    def _move_timed_out(self) -> None:
        t = self.target
        assert t is not None
        self._error(
            ErrorCode.SCHEDULER_MOVE_TIMEOUT,
            f"move {t.command_id} to yaw {t.yaw_deg} pitch {t.pitch_deg} did not settle within "
            f"{self.cfg.move_timeout_s}s; sent STOP, skipping the waypoint",
        )
        self._stop_motor()
        self._skip_waypoint(t)
        self._go(Trigger.MOVE_TIMEOUT)
        self._end_cycle()

    def _trigger_timed_out(self) -> None:
        c = self.capture
        assert c is not None
        missing = ", ".join(sorted(c.pending))
        self._error(
            ErrorCode.SCHEDULER_TRIGGER_TIMEOUT,
            f"capture {c.capture_id}: no frame from {missing} within {self.cfg.trigger_timeout_s}s; advancing",
            capture_id=c.capture_id,
        )
        self._finish_capture(Trigger.TRIGGER_TIMEOUT)

    def _on_motor_event(self, ev: MotorEvent) -> None:
        if ev.kind == "link_down":
            self._set_hold("motor_link", f"motor link down ({ev.reason or 'no reason given'})")
        elif ev.kind == "link_up":
            self._set_hold("motor_link", None)
        t = self.target
        running = t is not None and ev.command_id == t.command_id and self.phase in (Phase.MOVING, Phase.SETTLING)
        if running and ev.kind == "rejected" and ev.cause == MotorRejectCause.LINK_DOWN:
            # not the waypoint's fault: hold on it instead of skipping it (link_down follows)
            self._set_hold("motor_link", "motor link down")
            return
        if t is None or ev.command_id != t.command_id or self.phase not in (Phase.MOVING, Phase.SETTLING):
            return  # not about the running move (a STOP's answer, a stale command, a link event)
        if ev.kind == "rejected":
            self._error(
                ErrorCode.SCHEDULER_MOVE_REJECTED,
                f"gateway rejected move {t.command_id} to yaw {t.yaw_deg} pitch {t.pitch_deg}: "
                f"{ev.reason or 'no reason given'}; skipping the waypoint",
            )
            self._skip_waypoint(t)
            self._go(Trigger.MOVE_REJECTED)
            self._end_cycle()

    def _on_camera_status(self, st: CameraStatus) -> None:
        self._set_hold(f"spool_full:{st.label}", f"{st.label}: spool full" if st.spool_full else None)
        self.cameras_known.add(st.label)
        if st.online:
            self.cameras_online.add(st.label)
        else:
            self.cameras_online.discard(st.label)
        # cameras were there and none is now (the camera-service is down): a capture would be empty
        none = bool(self.cameras_known) and not self.cameras_online
        self._set_hold("cameras", "no camera online" if none else None)
        if st.online:
            return
        c = self.capture
        if self.phase is Phase.TRIGGERING and c is not None and st.label in c.pending:
            c.pending.discard(st.label)
            self._error(
                ErrorCode.SCHEDULER_CAMERA_LOST,
                f"camera {st.label} went offline during capture {c.capture_id}",
                capture_id=c.capture_id,
            )
            if not c.pending:
                self._finish_capture(Trigger.CAPTURED)

    def _on_frame(self, fr: FrameArrived) -> None:
        c = self.capture
        if self.phase is not Phase.TRIGGERING or c is None or fr.capture_id != c.capture_id:
            return  # a late frame of an earlier capture (already timed out) or not ours
        c.pending.discard(fr.label)
        if not c.pending:
            self._finish_capture(Trigger.CAPTURED)

    def _on_control(self, req: ControlRequest) -> None:
        if self.phase is Phase.BOOT:
            self._deferred.append(req)  # answered once the retained state is known
            return
        corr = control.correlation_of(req.request_id, req.data)
        result: dict[str, Any] = {"correlation_id": corr, "request_id": req.request_id}
        try:
            changes = control.check_request(
                req.data, known_target_hdg=self.target_hdg, yaw_limits=self.cfg.yaw_limits_deg
            )
        except control.Rejected as exc:
            self._publish(RESULT, {**result, "accepted": False, "reason": str(exc)[:512]})
            log.info("control request %s rejected: %s", corr, exc)
            return
        self._publish(RESULT, {**result, "accepted": True, "applied": dict(changes)})  # the answer first
        self._apply(changes)

    def _apply(self, changes: dict[str, Any]) -> None:
        old_code, old_hdg = self.control_code, self.target_hdg
        self.interval_s = changes.get("interval_s", self.interval_s)
        self.target_hdg = changes.get("target_hdg", self.target_hdg)
        self.control_code = changes.get("control_code", self.control_code)
        self.active = changes.get("active", self.active)
        retarget = self.control_code != old_code or (
            self.control_code == ControlCode.POINT and self.target_hdg != old_hdg
        )
        moving = self.phase in (Phase.MOVING, Phase.SETTLING)
        if moving and not self.active:
            self._stop_motor()  # pause: stop where we are; resume moves to the same waypoint at once
            self._go(Trigger.PAUSE)
            self.target = None
            self._settle_since = None
            self._cycle_end = None
        elif moving and retarget:
            self._command_move(Trigger.RETARGET)
        elif retarget and self.phase is Phase.TRIGGERING:
            self._retarget_pending = True
        elif retarget and self.phase in (Phase.IDLE, Phase.FAULT):
            self._cycle_end = None

    _HANDLERS: ClassVar[dict[type, Callable[[SchedulerCore, Any], None]]] = {
        Connected: _on_connected,
        RestoreState: _on_restore,
        Telemetry: _on_telemetry,
        MotorEvent: _on_motor_event,
        CameraStatus: _on_camera_status,
        FrameArrived: _on_frame,
        ControlRequest: _on_control,
        TimerFired: _on_timer,
    }
