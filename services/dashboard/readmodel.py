"""Pure: the dashboard's read model — bus events folded into the current rig state (no I/O, the clock is
passed in). The shell feeds every event of fgc/<rig>/# to `apply` and renders `snapshot(now_ms)`.

What it keeps: each service's retained status and when it was last heard from; the motor's last
telemetry; the scheduler's retained state; each camera's status, counters and latest stored image; the
recent captures with the cameras they waited for and the ones still missing; the latest errors, gaps
and control results; a per-second history of yaw/pitch and the capture rate; the coverage mosaic and
the live tail.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, ClassVar

from fgc_common.clock import rfc3339_ms
from fgc_common.registry import ErrorCode, EventType, rig_root

from .config import Grid
from .coverage import Coverage
from .tail import Tail

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

T = EventType
RECENT_CAPTURES = 30
RECENT_ERRORS = 30
RECENT_GAPS = 20
RECENT_RESULTS = 20
RATE_BUCKET_S = 10
PENDING_S = 10.0  # a capture shows as pending this long, until the scheduler's state names its timeout
PENDING_MARGIN_S = 2.0  # beyond the scheduler's trigger timeout: its error or the frames have arrived by then
CAPTURE_ERRORS = {ErrorCode.SCHEDULER_TRIGGER_TIMEOUT, ErrorCode.SCHEDULER_CAMERA_LOST}


def envelope_ms(env: dict[str, Any]) -> int | None:
    try:
        return int(datetime.fromisoformat(str(env["time"]).replace("Z", "+00:00")).timestamp() * 1000)
    except (KeyError, ValueError):
        return None


def _age_s(now_ms: int, then_ms: int | None) -> float | None:
    return None if then_ms is None else round(max(0, now_ms - then_ms) / 1000, 1)


@dataclass
class CaptureView:
    capture_id: str
    trigger_ms: int
    yaw_deg: float
    pitch_deg: float
    grid_index: int | None
    expected: list[str]  # cameras online when it was triggered
    stored: dict[str, int] = field(default_factory=dict)  # label -> unix_ms of the stored image
    failed: dict[str, str] = field(default_factory=dict)  # label or "*" -> error code
    closed: bool = False  # the scheduler gave up waiting (trigger timeout) or every camera answered

    def view(self, now_ms: int, pending_ms: int) -> dict[str, Any]:
        missing = [lb for lb in self.expected if lb not in self.stored]
        if not missing and self.expected:
            status = "complete"
        elif self.closed or now_ms - self.trigger_ms > pending_ms or self.failed:
            status = "incomplete" if self.stored else "failed"
        else:
            status = "pending"
        return {
            "capture_id": self.capture_id,
            "trigger_ms": self.trigger_ms,
            "age_s": _age_s(now_ms, self.trigger_ms),
            "yaw_deg": self.yaw_deg,
            "pitch_deg": self.pitch_deg,
            "grid_index": self.grid_index,
            "expected": self.expected,
            "stored": sorted(self.stored),
            "missing": missing,
            "failed": self.failed,
            "status": status,
        }


class RigState:
    def __init__(self, rig: str, grid: Grid | None = None, *, history_s: int = 600, pending_s: float = PENDING_S):
        """grid and pending_s: until the scheduler's retained state brings its own grid and trigger timeout."""
        grid = grid or Grid()
        self.rig = rig
        self.root = rig_root(rig) + "/"
        self.grid = grid
        self.history_s = history_s
        self.pending_ms = int(pending_s * 1000)
        self.services: dict[str, dict[str, Any]] = {}
        self.heard_ms: dict[str, int] = {}
        self.telemetry: dict[str, Any] | None = None
        self.telemetry_ms: int | None = None
        self.motor_link: dict[str, Any] | None = None
        self.scheduler: dict[str, Any] | None = None
        self.scheduler_ms: int | None = None
        self.cameras: dict[str, dict[str, Any]] = {}
        self.camera_since_ms: dict[str, int] = {}
        self.camera_lost: dict[str, int] = {}
        self.camera_latest: dict[str, dict[str, Any]] = {}
        self.stored_count: dict[str, int] = {}
        self.frame_count: dict[str, int] = {}
        self.captures: OrderedDict[str, CaptureView] = OrderedDict()
        self.errors: deque[dict[str, Any]] = deque(maxlen=RECENT_ERRORS)
        self.error_counts: dict[str, int] = {}
        self.gaps: deque[dict[str, Any]] = deque(maxlen=RECENT_GAPS)
        self.results: deque[dict[str, Any]] = deque(maxlen=RECENT_RESULTS)
        self.positions: deque[tuple[int, float, float | None]] = deque()  # (second, yaw, pitch), one a second
        self.trigger_times: deque[int] = deque()
        self.stored_times: deque[int] = deque()
        self.disk: dict[str, Any] = {}
        self.coverage = Coverage(grid)
        self.tail = Tail()
        self.events_seen = 0
        self.rejected_count = 0
        self.last_rejected: dict[str, Any] | None = None

    # ---- folding ---------------------------------------------------------------------------------
    def apply(self, topic: str, env: dict[str, Any], retained: bool, now_ms: int) -> None:
        """Fold one validated event. A retained copy counts as heard at its envelope time, not now."""
        self.events_seen += 1
        at = (envelope_ms(env) or now_ms) if retained else now_ms
        service = self._service_of(str(env.get("source", "")))
        if service:
            self.heard_ms[service] = max(self.heard_ms.get(service, 0), at)
        self.tail.add(topic, env, retained, now_ms)
        data = env.get("data") if isinstance(env.get("data"), dict) else {}
        handler = self._handlers.get(env.get("type", ""))
        if handler is not None:
            handler(self, topic, env, data, at)

    def rejected(self, topic: str, code: str, reason: str, now_ms: int) -> None:
        """A message that failed validation (its consumer reports it on the error topic; shown, not repeated)."""
        self.rejected_count += 1
        self.last_rejected = {"topic": topic, "code": code, "reason": reason[:300], "at_ms": now_ms}

    def seed(self, env: dict[str, Any]) -> None:
        """A past trigger or stored event from the recorder's store: fills the mosaic and each camera's
        latest image after a restart, without touching the live state."""
        data = env.get("data") or {}
        if env.get("type") == T.SCHEDULER_STATE:  # only its grid and timeout: the live state comes retained
            self._scheduler_settings(data)
        elif env.get("type") == T.CAMERA_TRIGGER:
            self.coverage.on_trigger(data)
        elif env.get("type") == T.IMAGE_STORED:
            self.coverage.on_stored(data)
            self._latest_image(data)

    def seed_error(self, data: dict[str, Any], at_ms: int) -> None:
        self.errors.append({**data, "at_ms": at_ms})

    def seed_gap(self, gap: dict[str, Any]) -> None:
        self.gaps.append({**gap, "at_ms": gap.get("detected_ms")})

    def set_disk(self, disk: dict[str, Any]) -> None:
        self.disk = dict(disk)

    def _service_of(self, source: str) -> str | None:
        return source[len(self.root) :] if source.startswith(self.root) else None

    def _on_status(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        name = data.get("service")
        if isinstance(name, str):
            self.services[name] = {**data, "status_ms": at}

    def _on_telemetry(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        self.telemetry, self.telemetry_ms = data, at
        yaw = data.get("yaw", {}).get("degrees")
        pitch = (data.get("pitch") or {}).get("degrees")
        if not isinstance(yaw, (int, float)):
            return
        second = at // 1000
        if self.positions and self.positions[-1][0] == second:
            self.positions[-1] = (second, yaw, pitch)
        else:
            self.positions.append((second, yaw, pitch))
        while self.positions and self.positions[0][0] < second - self.history_s:
            self.positions.popleft()

    def _on_motor_event(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        if data.get("kind") in ("link_up", "link_down", "fault", "fault_cleared"):
            self.motor_link = {**data, "at_ms": at}

    def _on_scheduler(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        self.scheduler, self.scheduler_ms = data, at
        self._scheduler_settings(data)
        if data.get("control_code") == 1 and isinstance(data.get("target_hdg"), (int, float)):
            self.coverage.on_heading(float(data["target_hdg"]), at)

    def _scheduler_settings(self, data: dict[str, Any]) -> None:
        """The scan grid and trigger timeout the scheduler runs with, from its state (never its config)."""
        grid = Grid.from_state(data.get("grid"))
        if grid is not None and grid != self.grid:  # the scheduler started with another grid: draw that one
            self.grid = grid
            self.coverage.regrid(grid)
        timeout = data.get("trigger_timeout_s")
        if isinstance(timeout, (int, float)):  # a capture is pending while the scheduler would still wait
            self.pending_ms = int((timeout + PENDING_MARGIN_S) * 1000)

    def _on_camera_status(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        label = data.get("label")
        if not isinstance(label, str):
            return
        old = self.cameras.get(label)
        if old is None or bool(old.get("online")) != bool(data.get("online")):
            self.camera_since_ms[label] = at
            if old is not None and old.get("online") and not data.get("online"):
                self.camera_lost[label] = self.camera_lost.get(label, 0) + 1
        self.cameras[label] = data

    def _on_trigger(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        cid = data.get("capture_id")
        if not isinstance(cid, str) or cid in self.captures:
            return
        online = sorted(lb for lb, c in self.cameras.items() if c.get("online"))
        expected = [lb for lb in online if not data.get("labels") or lb in data["labels"]]
        t = int(data.get("unix_ms", at))
        self.captures[cid] = CaptureView(
            cid, t, data.get("yaw_deg", 0.0), data.get("pitch_deg", 0.0), data.get("grid_index"), expected
        )
        while len(self.captures) > RECENT_CAPTURES:
            self.captures.popitem(last=False)
        self.coverage.on_trigger(data)
        self.trigger_times.append(at)
        self._trim(self.trigger_times, at)

    def _on_frame(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        label = data.get("label")
        if isinstance(label, str):
            self.frame_count[label] = self.frame_count.get(label, 0) + 1

    def _on_stored(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        label, cid = data.get("label"), data.get("capture_id")
        if not isinstance(label, str):
            return
        self.stored_count[label] = self.stored_count.get(label, 0) + 1
        self._latest_image(data)
        self.coverage.on_stored(data)
        cap = self.captures.get(cid) if isinstance(cid, str) else None
        if cap is not None:
            cap.stored[label] = int(data.get("unix_ms", at))
            if cap.expected and set(cap.expected) <= set(cap.stored):
                cap.closed = True
        self.stored_times.append(at)
        self._trim(self.stored_times, at)

    def _latest_image(self, data: dict[str, Any]) -> None:
        label = str(data["label"])  # schema-valid: every stored event names its camera
        old = self.camera_latest.get(label)
        if old is None or int(data.get("unix_ms", 0)) >= old["unix_ms"]:
            self.camera_latest[label] = {
                "capture_id": data.get("capture_id"),
                "unix_ms": int(data.get("unix_ms", 0)),
                "thumbnail": bool(data.get("thumbnail_path")),
                "bytes": data.get("bytes"),
                "encode_ms": data.get("encode_ms"),
            }

    def _on_error(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        code = str(data.get("code", ""))
        self.errors.append({**data, "at_ms": at, "source": env.get("source")})
        self.error_counts[code] = self.error_counts.get(code, 0) + 1
        cap = self.captures.get(data.get("capture_id") or "")
        if cap is None:
            return
        if code in CAPTURE_ERRORS:
            cap.closed = code == ErrorCode.SCHEDULER_TRIGGER_TIMEOUT or cap.closed
            cap.failed.setdefault("*", code)
        label = str(data.get("message", "")).split(":", 1)[0]
        if data.get("service") == "camera_service" and label in cap.expected:
            cap.failed[label] = code

    def _on_gap(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        self.gaps.append({**data, "at_ms": at})

    def _on_result(self, topic: str, env: dict[str, Any], data: dict[str, Any], at: int) -> None:
        self.results.append({**data, "at_ms": at})

    def _trim(self, times: deque[int], now_ms: int) -> None:
        while times and times[0] < now_ms - self.history_s * 1000:
            times.popleft()

    _handlers: ClassVar[dict[str, Any]] = {
        T.SERVICE_STATUS: _on_status,
        T.MOTOR_TELEMETRY: _on_telemetry,
        T.MOTOR_EVENT: _on_motor_event,
        T.SCHEDULER_STATE: _on_scheduler,
        T.CAMERA_STATUS: _on_camera_status,
        T.CAMERA_TRIGGER: _on_trigger,
        T.CAMERA_FRAME: _on_frame,
        T.IMAGE_STORED: _on_stored,
        T.ERROR: _on_error,
        T.RECORDER_GAP: _on_gap,
        T.CONTROL_RESULT: _on_result,
    }

    # ---- views ----------------------------------------------------------------------------------
    def snapshot(self, now_ms: int) -> dict[str, Any]:
        return {
            "rig": self.rig,
            "now_ms": now_ms,
            "now": rfc3339_ms(now_ms),
            "events_seen": self.events_seen,
            "rejected": {"count": self.rejected_count, "last": self.last_rejected},
            "services": self._services_view(now_ms),
            "motor": self._motor_view(now_ms),
            "scheduler": self._scheduler_view(now_ms),
            "cameras": self._cameras_view(now_ms),
            "captures": self._captures_view(now_ms),
            "errors": [{**e, "age_s": _age_s(now_ms, e.get("at_ms"))} for e in reversed(self.errors)],
            "gaps": [{**g, "age_s": _age_s(now_ms, g.get("at_ms"))} for g in reversed(self.gaps)],
            "results": list(reversed(self.results)),
            "disk": self.disk,
            "history": self.history(now_ms),
        }

    def _services_view(self, now_ms: int) -> list[dict[str, Any]]:
        out = []
        for name in sorted(self.services):
            s = self.services[name]
            out.append(
                {
                    "name": name,
                    "state": s.get("state"),
                    "online": s.get("state") == "online",
                    "version": s.get("version"),
                    "reason": s.get("reason"),
                    "host": s.get("host"),
                    "pid": s.get("pid"),
                    "started_at": s.get("started_at"),
                    "heard_s": _age_s(now_ms, self.heard_ms.get(name)),
                }
            )
        return out

    def _motor_view(self, now_ms: int) -> dict[str, Any]:
        t = self.telemetry or {}
        target = (self.scheduler or {}).get("target")

        def axis(name: str) -> dict[str, Any] | None:
            a = t.get(name)
            return (
                None
                if not isinstance(a, dict)
                else {k: a.get(k) for k in ("degrees", "counts", "state", "standstill", "fault")}
            )

        return {
            "yaw": axis("yaw"),
            "pitch": axis("pitch"),
            "age_s": _age_s(now_ms, self.telemetry_ms),
            "target": target if isinstance(target, dict) else None,
            "link": self.motor_link,
        }

    def _scheduler_view(self, now_ms: int) -> dict[str, Any] | None:
        s = self.scheduler
        if s is None:
            return None
        code = s.get("control_code")
        index = s.get("grid_index")
        nxt: dict[str, Any] | None = None
        if code == 0 and isinstance(index, int) and 0 <= index < len(self.grid.points):
            nxt = {"yaw_deg": self.grid.points[index][0], "pitch_deg": self.grid.points[index][1]}
        elif code == 1 and s.get("target_hdg") is not None:
            nxt = {"heading": s.get("target_hdg")}
        phase = s.get("phase")
        if phase == "fault":
            condition = "error"
        elif not s.get("active"):
            condition = "paused"
        else:
            condition = "running"
        return {
            **s,
            "mode": "scan" if code == 0 else "point",
            "condition": condition,
            "next_waypoint": nxt,
            "age_s": _age_s(now_ms, self.scheduler_ms),
        }

    def _cameras_view(self, now_ms: int) -> list[dict[str, Any]]:
        out = []
        for label in sorted(set(self.cameras) | set(self.camera_latest)):
            c = self.cameras.get(label, {})
            latest = self.camera_latest.get(label)
            out.append(
                {
                    "label": label,
                    "online": bool(c.get("online")),
                    "known": label in self.cameras,
                    "reason": c.get("reason"),
                    "model": c.get("model"),
                    "vendor": c.get("vendor"),
                    "serial": c.get("serial"),
                    "address": c.get("address"),
                    "settings": c.get("settings") or {},
                    "stats": c.get("stats") or {},
                    "since_s": _age_s(now_ms, self.camera_since_ms.get(label)),
                    "lost": self.camera_lost.get(label, 0),
                    "frames_seen": self.frame_count.get(label, 0),
                    "stored_seen": self.stored_count.get(label, 0),
                    "latest": None if latest is None else {**latest, "age_s": _age_s(now_ms, latest["unix_ms"])},
                }
            )
        return out

    def _captures_view(self, now_ms: int) -> dict[str, Any]:
        minute = now_ms - 60_000
        return {
            "per_minute": sum(1 for t in self.trigger_times if t >= minute),
            "stored_per_minute": sum(1 for t in self.stored_times if t >= minute),
            "total": (self.scheduler or {}).get("captures_total"),
            "recent": [c.view(now_ms, self.pending_ms) for c in reversed(self.captures.values())],
        }

    def history(self, now_ms: int) -> dict[str, Any]:
        """Yaw/pitch one sample a second and triggers per RATE_BUCKET_S over the last history_s."""
        start_s = now_ms // 1000 - self.history_s + 1  # the window (now - history_s, now]
        positions = [(s, y, p) for s, y, p in self.positions if s >= start_s]
        buckets = self.history_s // RATE_BUCKET_S
        rate = [0] * buckets
        for t in self.trigger_times:
            i = (t // 1000 - start_s) // RATE_BUCKET_S
            if 0 <= i < buckets:
                rate[i] += 1
        return {
            "start_s": start_s,
            "span_s": self.history_s,
            "t": [s - start_s for s, _, _ in positions],
            "yaw": [round(y, 3) for _, y, _ in positions],
            "pitch": [None if p is None else round(p, 3) for _, _, p in positions],
            "rate_bucket_s": RATE_BUCKET_S,
            "rate": rate,
        }

    def coverage_view(self, now_ms: int) -> dict[str, Any]:
        labels = sorted(set(self.cameras) | set(self.camera_latest))
        s = self.scheduler or {}
        current = s.get("grid_index") if s.get("control_code") == 0 else None
        return {
            **self.coverage.view(now_ms, labels, current),
            "mode": None if not s else ("scan" if s.get("control_code") == 0 else "point"),
            "now_ms": now_ms,
        }
