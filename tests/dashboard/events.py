"""Builders of schema-valid events for the dashboard's tests: a recorded sequence is a list of
(topic, envelope, retained, received_ms) as the recorder would hold it."""

from __future__ import annotations

from typing import Any

from fgc_common.clock import rfc3339_ms
from fgc_common.envelope import make_envelope
from fgc_common.registry import EventType, kind
from fgc_common.schemas import store

RIG = "rig1"
T0 = 1_797_130_000_000  # unix ms of the first event of every sequence

Recorded = tuple[str, dict[str, Any], bool, int]


class Sequence:
    """Appends valid events with increasing times; `events` is what a test feeds the read model."""

    def __init__(self, start_ms: int = T0):
        self.now = start_ms
        self.events: list[Recorded] = []
        self._seq: dict[str, int] = {}

    def at(self, ms: int) -> Sequence:
        self.now = ms
        return self

    def after(self, ms: int) -> Sequence:
        self.now += ms
        return self

    def emit(self, service: str, event_type: str, data: dict[str, Any], retained: bool = False, **params: str):
        k = kind(event_type)
        if "service" in k.params:
            params.setdefault("service", service)
        self._seq[service] = self._seq.get(service, 0) + 1
        env = make_envelope(f"fgc/{RIG}/{service}", event_type, data, self._seq[service], time_ms=self.now)
        store().validate_event(env)
        self.events.append((k.topic_for(RIG, **params), env, retained, self.now))
        return env

    # ---- one helper a kind of event -----------------------------------------------------------
    def status(self, service: str, state: str = "online", reason: str | None = None, retained: bool = False):
        data = {"service": service, "state": state, "version": "0.1.0"}
        if reason:
            data["reason"] = reason
        return self.emit(service, EventType.SERVICE_STATUS, data, retained)

    def telemetry(self, yaw: float, pitch: float = 0.0, still: bool = True):
        def axis(deg: float) -> dict[str, Any]:
            state = "idle" if still else "moving"
            return {
                "state": state,
                "counts": round(deg * 100),
                "degrees": deg,
                "flags": 0,
                "standstill": still,
                "fault": False,
            }

        data = {"yaw": axis(yaw), "pitch": axis(pitch), "received_unix_ms": self.now}
        return self.emit("motor_gateway", EventType.MOTOR_TELEMETRY, data)

    def camera(self, label: str, online: bool, reason: str | None = None, frames: int = 0):
        data: dict[str, Any] = {"label": label, "online": online}
        if online:
            data.update(
                model="Fake",
                serial=f"FGC-SIM-{label[-1]}",
                address="127.0.0.1",
                settings={"PixelFormat": "Mono8", "Width": 640, "Height": 480},
                stats={"frames": frames, "incomplete": 0, "timeouts": 0},
            )
        if reason:
            data["reason"] = reason
        return self.emit("camera_service", EventType.CAMERA_STATUS, data, True, label=label)

    def scheduler(
        self,
        *,
        code: int = 0,
        active: bool = True,
        phase: str = "idle",
        index: int = 0,
        hdg: float | None = None,
        last_error: str | None = None,
        target: dict | None = None,
        **extra: Any,
    ):
        data = {
            "control_code": code,
            "active": active,
            "phase": phase,
            "grid_index": index,
            "grid_direction": 1,
            "grid_size": 10,
            "target_hdg": hdg,
            "interval_s": 2.0,
            "target": target,
            "last_capture": None,
            "captures_total": 0,
            "last_error": last_error,
            **extra,
        }
        return self.emit("scheduler", EventType.SCHEDULER_STATE, data, True)

    def move(self, command_id: str, yaw: float, pitch: float = 0.0):
        return self.emit(
            "scheduler",
            EventType.MOTOR_CMD,
            {"command_id": command_id, "action": "move", "yaw_deg": yaw, "pitch_deg": pitch},
        )

    def trigger(self, capture_id: str, yaw: float, pitch: float = 0.0, grid_index: int | None = None):
        data: dict[str, Any] = {"capture_id": capture_id, "unix_ms": self.now, "yaw_deg": yaw, "pitch_deg": pitch}
        if grid_index is not None:
            data["grid_index"] = grid_index
        return self.emit("scheduler", EventType.CAMERA_TRIGGER, data)

    def frame(self, capture_id: str, label: str, trigger_ms: int, yaw: float = 0.0, pitch: float = 0.0):
        data = {
            "capture_id": capture_id,
            "label": label,
            "spool_path": f"/spool/{capture_id}-{label}.frame",
            "width": 640,
            "height": 480,
            "pixel_format": "Mono8",
            "unix_ms": trigger_ms,
            "yaw_deg": yaw,
            "pitch_deg": pitch,
            "frame_id": 1,
        }
        return self.emit("camera_service", EventType.CAMERA_FRAME, data, label=label)

    def stored(
        self,
        capture_id: str,
        label: str,
        trigger_ms: int,
        yaw: float = 0.0,
        pitch: float = 0.0,
        output_dir: str = "/data",
        thumbnail: bool = True,
    ):
        path = f"{output_dir}/{label}/{trigger_ms}.jxl"
        data = {
            "capture_id": capture_id,
            "label": label,
            "path": path,
            "unix_ms": trigger_ms,
            "yaw_deg": yaw,
            "pitch_deg": pitch,
            "width": 480,
            "height": 640,
            "bytes": 1000,
            "encode_ms": 12.5,
            "pixel_format": "Mono8",
            "lossless": True,
            "effort": 1,
            "thumbnail_path": path.replace(".jxl", ".thumb.jpg") if thumbnail else None,
            "frame_id": 1,
        }
        return self.emit("encoder_worker", EventType.IMAGE_STORED, data, label=label)

    def error(self, service: str, code: str, message: str, capture_id: str | None = None):
        data: dict[str, Any] = {"service": service, "code": code, "message": message}
        if capture_id:
            data["capture_id"] = capture_id
        return self.emit(service, EventType.ERROR, data)

    def gap(self, source: str, expected: int, received: int):
        return self.emit(
            "recorder",
            EventType.RECORDER_GAP,
            {"source": source, "expected": expected, "received": received, "missing": received - expected},
        )

    def result(self, correlation_id: str, accepted: bool, reason: str | None = None):
        data: dict[str, Any] = {"correlation_id": correlation_id, "accepted": accepted}
        if reason:
            data["reason"] = reason
        return self.emit("scheduler", EventType.CONTROL_RESULT, data)

    def capture(
        self,
        capture_id: str,
        yaw: float,
        pitch: float,
        labels: list[str],
        grid_index: int | None = None,
        output_dir: str = "/data",
    ):
        """A whole capture: trigger, then each named camera's frame and stored image."""
        t = self.now
        self.trigger(capture_id, yaw, pitch, grid_index)
        for lb in labels:
            self.after(20).frame(capture_id, lb, t, yaw, pitch)
        for lb in labels:
            self.after(30).stored(capture_id, lb, t, yaw, pitch, output_dir)
        return t


def iso(ms: int) -> str:
    return rfc3339_ms(ms)
