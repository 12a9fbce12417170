"""Pure: the trace of one capture — every event from the motor command through settle, trigger, each
camera's frame and stored image, in time order with the time between steps (no I/O)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Protocol

from fgc_common.registry import EventType

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

T = EventType
MAX_TELEMETRY_STEPS = 24


class EventLike(Protocol):
    """What the trace reads of an event (the recorder's StoredEvent is one; its fields are read-only)."""

    @property
    def id(self) -> str: ...
    @property
    def type(self) -> str: ...
    @property
    def source(self) -> str: ...
    @property
    def topic(self) -> str: ...
    @property
    def time(self) -> str: ...
    @property
    def time_ms(self) -> int: ...
    @property
    def pos(self) -> int: ...

    @property
    def data(self) -> dict[str, Any]: ...


def _still(data: dict[str, Any]) -> bool:
    axes = [a for a in (data.get("yaw"), data.get("pitch")) if isinstance(a, dict)]
    return bool(axes) and all(a.get("standstill") and a.get("state") == "idle" for a in axes)


def _position(data: dict[str, Any]) -> str:
    yaw = (data.get("yaw") or {}).get("degrees")
    pitch = (data.get("pitch") or {}).get("degrees")
    return f"yaw {yaw}°" + ("" if pitch is None else f", pitch {pitch}°")


def _summary(ev: EventLike) -> tuple[str, str | None]:
    """(what happened, camera label or None) in a few words."""
    d = ev.data
    label = d.get("label") if isinstance(d.get("label"), str) else None
    if ev.type == T.MOTOR_CMD:
        return f"move {d.get('command_id')} to yaw {d.get('yaw_deg')}°, pitch {d.get('pitch_deg')}°", None
    if ev.type == T.MOTOR_EVENT:
        return f"motor {d.get('kind')} {d.get('command_id', '')} {d.get('reason', '')}".strip(), None
    if ev.type == T.SCHEDULER_STATE:
        return f"scheduler phase {d.get('phase')}", None
    if ev.type == T.MOTOR_TELEMETRY:
        return ("at rest: " if _still(d) else "moving: ") + _position(d), None
    if ev.type == T.CAMERA_TRIGGER:
        grid = f", grid index {d['grid_index']}" if "grid_index" in d else ""
        return f"trigger at encoder yaw {d.get('yaw_deg')}°, pitch {d.get('pitch_deg')}°{grid}", None
    if ev.type == T.CAMERA_FRAME:
        return f"{label} frame {d.get('frame_id')} {d.get('width')}×{d.get('height')} {d.get('pixel_format')}", label
    if ev.type == T.IMAGE_STORED:
        return f"{label} stored {d.get('path')} ({d.get('bytes')} bytes, encoded in {d.get('encode_ms')} ms)", label
    if ev.type == T.ERROR:
        return f"error {d.get('code')} from {d.get('service')}: {d.get('message')}", label
    return ev.type, label


STEP_NAMES: dict[str, str] = {
    T.MOTOR_CMD: "command",
    T.MOTOR_EVENT: "motor",
    T.SCHEDULER_STATE: "phase",
    T.MOTOR_TELEMETRY: "telemetry",
    T.CAMERA_TRIGGER: "trigger",
    T.CAMERA_FRAME: "frame",
    T.IMAGE_STORED: "stored",
    T.ERROR: "error",
}


def build_trace(
    capture_id: str,
    capture_events: Iterable[EventLike],
    move: EventLike | None,
    around: Iterable[EventLike] = (),
) -> dict[str, Any]:
    """capture_events: everything carrying the capture id (trigger, frames, stored images, errors);
    move: the command that led to it; around: motor events, scheduler states and telemetry from the
    command to the trigger, of which the ones about that command are kept (telemetry: where motion
    starts or stops)."""
    steps: list[EventLike] = list(capture_events)
    telemetry_seen = 0
    if move is not None:
        cmd_id = move.data.get("command_id")
        steps.append(move)
        last_phase = None
        was_still: bool | None = None
        telemetry_kept = 0
        for ev in sorted(around, key=lambda e: (e.time_ms, e.pos)):
            if ev.time_ms < move.time_ms:
                continue
            d = ev.data
            if ev.type == T.MOTOR_EVENT and d.get("command_id") == cmd_id:
                steps.append(ev)
            elif ev.type == T.SCHEDULER_STATE and (d.get("target") or {}).get("command_id") == cmd_id:
                if d.get("phase") != last_phase:
                    steps.append(ev)
                    last_phase = d.get("phase")
            elif ev.type == T.MOTOR_TELEMETRY:
                telemetry_seen += 1
                still = _still(d)
                if still != was_still and telemetry_kept < MAX_TELEMETRY_STEPS:
                    steps.append(ev)
                    telemetry_kept += 1
                was_still = still
    steps.sort(key=lambda e: (e.time_ms, e.pos))
    out: list[dict[str, Any]] = []
    start = steps[0].time_ms if steps else None
    prev = start
    for ev in steps:
        what, label = _summary(ev)
        out.append(
            {
                "step": STEP_NAMES.get(ev.type, ev.type),
                "type": ev.type,
                "time": ev.time,
                "time_ms": ev.time_ms,
                "since_start_ms": ev.time_ms - start if start is not None else 0,
                "delta_ms": ev.time_ms - prev if prev is not None else 0,
                "source": ev.source,
                "topic": ev.topic,
                "label": label,
                "what": what,
                "event_id": ev.id,
                "data": ev.data,
            }
        )
        prev = ev.time_ms
    stored = sorted({s["label"] for s in out if s["step"] == "stored" and s["label"]})
    frames = sorted({s["label"] for s in out if s["step"] == "frame" and s["label"]})
    return {
        "capture_id": capture_id,
        "steps": out,
        "stored_labels": stored,
        "frame_labels": frames,
        "move_found": move is not None,
        "telemetry_samples": telemetry_seen,
        "total_ms": (out[-1]["time_ms"] - out[0]["time_ms"]) if out else 0,
    }
