"""Pure: the fleet's live read model — every rig's bridged events folded into the rig dashboard's own
read model (dashboard.readmodel.RigState, one a rig), plus when each rig was last heard from and its
uplink's latest state. The shell feeds every message of fgc/+/# on the central broker to `apply`;
`rows(now_ms, stats)` joins that with the per-rig figures from PostgreSQL into the fleet table.

A rig is online while something of it arrived within offline_after_s: the bridge carries no
will of the rig's own broker (its notifications are off), so a retained "online" status at the
central broker says nothing about now; silence does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from dashboard.config import Grid
from dashboard.readmodel import RigState, envelope_ms
from fgc_common.registry import EventType

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

T = EventType
NO_GRID = Grid(())  # the site does not know a rig's scan grid: its coverage comes from the catalog
SORT_KEYS = (
    "rig",
    "online",
    "mode",
    "captures_per_hour",
    "lag_events",
    "lag_images",
    "oldest_unsent_s",
    "disk_free_bytes",
    "open_errors",
    "last_capture_ms",
    "heard_s",
    "events_at_site",
)


def rig_of(topic: str) -> str | None:
    parts = topic.split("/")
    return parts[1] if len(parts) >= 3 and parts[0] == "fgc" and parts[1] else None


@dataclass
class RigLive:
    state: RigState
    heard_ms: int | None = None  # the last live (not retained) message of this rig
    since_ms: int | None = None  # when it last turned online or offline
    was_online: bool = False
    uplink: dict[str, Any] | None = None
    uplink_ms: int | None = None
    results: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class RigStats:
    """A rig's figures from PostgreSQL (the shell's query, one for every rig)."""

    captures_per_hour: int = 0
    open_errors: int = 0
    last_capture_id: str | None = None
    last_capture_ms: int | None = None
    last_label: str | None = None
    thumb_capture_id: str | None = None  # the newest image whose thumbnail the S3 store holds
    thumb_label: str | None = None
    events: int = 0


class Fleet:
    def __init__(self, offline_after_s: float, history_s: int = 600):
        self.offline_after_ms = int(offline_after_s * 1000)
        self.history_s = history_s
        self.rigs: dict[str, RigLive] = {}

    def known(self, rig: str) -> RigLive:
        live = self.rigs.get(rig)
        if live is None:
            live = self.rigs[rig] = RigLive(RigState(rig, NO_GRID, history_s=self.history_s))
        return live

    def apply(self, topic: str, env: dict[str, Any], retained: bool, now_ms: int) -> str | None:
        """Fold one validated event; returns its rig (None for a topic outside fgc/<rig>/...)."""
        rig = rig_of(topic)
        if rig is None:
            return None
        live = self.known(rig)
        live.state.apply(topic, env, retained, now_ms)
        if not retained:
            live.heard_ms = now_ms
        if env.get("type") == T.UPLINK_STATE and isinstance(env.get("data"), dict):
            at = (envelope_ms(env) or now_ms) if retained else now_ms
            if live.uplink_ms is None or at >= live.uplink_ms:
                live.uplink, live.uplink_ms = env["data"], at
        return rig

    def online(self, rig: str, now_ms: int) -> bool:
        live = self.rigs.get(rig)
        return bool(live and live.heard_ms is not None and now_ms - live.heard_ms <= self.offline_after_ms)

    def tick(self, now_ms: int) -> list[tuple[str, bool]]:
        """Rigs whose online state changed since the last tick: (rig, online now)."""
        changed = []
        for rig, live in self.rigs.items():
            on = self.online(rig, now_ms)
            if on != live.was_online or live.since_ms is None:
                live.was_online, live.since_ms = on, now_ms
                changed.append((rig, on))
        return changed

    def row(self, rig: str, now_ms: int, stats: RigStats | None = None) -> dict[str, Any]:
        live = self.known(rig)
        st = stats or RigStats()
        sched = live.state.scheduler or {}
        up = live.uplink or {}
        lag = up.get("lag") or {}
        on = self.online(rig, now_ms)
        latest = _latest(live.state)
        last_ms, last_id, last_label = st.last_capture_ms, st.last_capture_id, st.last_label
        if latest is not None and (last_ms is None or latest[1] > last_ms):
            last_id, last_ms, last_label = latest[0], latest[1], latest[2]
        mode = None if not sched else ("scan" if sched.get("control_code") == 0 else "point")
        return {
            "rig": rig,
            "online": on,
            "heard_s": _age(now_ms, live.heard_ms),
            "offline_for_s": None if on else _age(now_ms, live.heard_ms),
            "mode": mode,
            "active": sched.get("active"),
            "phase": sched.get("phase"),
            "target_hdg": sched.get("target_hdg"),
            "last_capture_id": last_id,
            "last_capture_ms": last_ms,
            "last_capture_age_s": _age(now_ms, last_ms),
            "last_label": last_label,
            "thumb_capture_id": st.thumb_capture_id,
            "thumb_label": st.thumb_label,
            "captures_per_hour": st.captures_per_hour,
            "links": up.get("links"),
            "uplink_paused": up.get("paused"),
            "lag_events": lag.get("events"),
            "lag_telemetry": lag.get("telemetry"),
            "lag_images": lag.get("images"),
            "lag_bytes": lag.get("bytes"),
            "oldest_unsent_s": lag.get("oldest_unsent_s"),
            "uplink_age_s": _age(now_ms, live.uplink_ms),
            "disk_free_bytes": up.get("disk_free_bytes"),
            "open_errors": st.open_errors,
            "events_at_site": st.events,
        }

    def rows(self, now_ms: int, stats: dict[str, RigStats], rigs: list[str] | None = None) -> list[dict[str, Any]]:
        names = sorted(set(self.rigs) | set(stats) | set(rigs or []))
        return [self.row(r, now_ms, stats.get(r)) for r in names]


def _latest(state: RigState) -> tuple[str, int, str] | None:
    best: tuple[str, int, str] | None = None
    for label, img in state.camera_latest.items():
        if best is None or int(img["unix_ms"]) > best[1]:
            best = (str(img.get("capture_id")), int(img["unix_ms"]), label)
    return best


def _age(now_ms: int, then_ms: int | None) -> float | None:
    return None if then_ms is None else round(max(0, now_ms - then_ms) / 1000, 1)


def select(
    rows: list[dict[str, Any]], *, sort: str = "rig", desc: bool = False, q: str = "", state: str = ""
) -> list[dict[str, Any]]:
    """The fleet table filtered (rig name substring, online/offline) and sorted by one column (None last)."""
    out = [r for r in rows if q.lower() in r["rig"].lower()]
    if state in ("online", "offline"):
        out = [r for r in out if r["online"] == (state == "online")]
    key = sort if sort in SORT_KEYS else "rig"
    present = [r for r in out if r.get(key) is not None]
    absent = [r for r in out if r.get(key) is None]
    present.sort(key=lambda r: r["rig"])
    present.sort(key=lambda r: r[key], reverse=desc)  # stable: equal values stay in rig order
    return present + absent
