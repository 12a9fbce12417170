"""Pure: the coverage mosaic — the latest image of each camera at each scan-grid waypoint, and in control
code 1 the headings pointed at, folded from trigger and stored events (no I/O)."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from .config import Grid

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

MAX_TRACKED_TRIGGERS = 2000  # capture id -> grid index, for stored events that arrive after their trigger
MAX_HEADINGS = 48
POSITION_TOLERANCE_DEG = 0.5  # a stored event with no known trigger is placed on the waypoint this close


def _yaw_close(a: float, b: float, tol: float) -> bool:
    return abs((a - b + 180.0) % 360.0 - 180.0) <= tol


@dataclass
class Shot:
    capture_id: str
    unix_ms: int
    yaw_deg: float
    pitch_deg: float
    has_thumbnail: bool

    def view(self, now_ms: int) -> dict[str, Any]:
        return {
            "capture_id": self.capture_id,
            "unix_ms": self.unix_ms,
            "age_s": round(max(0, now_ms - self.unix_ms) / 1000, 1),
            "yaw_deg": self.yaw_deg,
            "pitch_deg": self.pitch_deg,
            "thumbnail": self.has_thumbnail,
        }


@dataclass
class Coverage:
    grid: Grid
    cells: dict[int, dict[str, Shot]] = field(default_factory=dict)  # grid index -> label -> latest shot
    headings: OrderedDict[float, dict[str, Shot]] = field(default_factory=OrderedDict)  # code 1, newest last
    heading_history: list[dict[str, Any]] = field(default_factory=list)  # operator headings, in order
    _grid_of: OrderedDict[str, int | None] = field(default_factory=OrderedDict)

    def on_trigger(self, data: dict[str, Any]) -> None:
        cid = data.get("capture_id")
        if not isinstance(cid, str):
            return
        self._grid_of[cid] = data.get("grid_index")
        self._grid_of.move_to_end(cid)
        while len(self._grid_of) > MAX_TRACKED_TRIGGERS:
            self._grid_of.popitem(last=False)

    def on_heading(self, heading: float, at_ms: int) -> None:
        """The scheduler's state named a (new) heading in control code 1."""
        if self.heading_history and self.heading_history[-1]["heading"] == heading:
            return
        self.heading_history.append({"heading": heading, "since_ms": at_ms})
        del self.heading_history[:-MAX_HEADINGS]

    def on_stored(self, data: dict[str, Any]) -> None:
        cid, label = data.get("capture_id"), data.get("label")
        if not isinstance(cid, str) or not isinstance(label, str):
            return
        shot = Shot(
            cid,
            int(data["unix_ms"]),
            float(data["yaw_deg"]),
            float(data["pitch_deg"]),
            bool(data.get("thumbnail_path")),
        )
        self._place(label, shot)

    def regrid(self, grid: Grid) -> None:
        """The scheduler's state named another grid: every shot kept is placed again on the new one."""
        shots = [
            (label, shot) for cell in (*self.cells.values(), *self.headings.values()) for label, shot in cell.items()
        ]
        self.grid, self.cells, self.headings = grid, {}, OrderedDict()
        for label, shot in sorted(shots, key=lambda ls: ls[1].unix_ms):
            self._place(label, shot)

    def _place(self, label: str, shot: Shot) -> None:
        cid = shot.capture_id
        if cid in self._grid_of:
            index = self._grid_of[cid]
        else:
            index = self._nearest_waypoint(shot.yaw_deg, shot.pitch_deg)
        if index is not None and 0 <= index < len(self.grid.points):
            self._keep_newest(self.cells.setdefault(index, {}), label, shot)
            return
        key = round(shot.yaw_deg % 360.0, 1)
        cell = self.headings.setdefault(key, {})
        self.headings.move_to_end(key)
        self._keep_newest(cell, label, shot)
        while len(self.headings) > MAX_HEADINGS:
            self.headings.popitem(last=False)

    @staticmethod
    def _keep_newest(cell: dict[str, Shot], label: str, shot: Shot) -> None:
        old = cell.get(label)
        if old is None or shot.unix_ms >= old.unix_ms:
            cell[label] = shot

    def _nearest_waypoint(self, yaw: float, pitch: float) -> int | None:
        for i, (wy, wp) in enumerate(self.grid.points):
            if _yaw_close(yaw, wy, POSITION_TOLERANCE_DEG) and abs(pitch - wp) <= POSITION_TOLERANCE_DEG:
                return i
        return None

    def view(self, now_ms: int, labels: list[str], current_index: int | None = None) -> dict[str, Any]:
        """Rows of pitch (highest first) x columns of yaw; a cell per waypoint with each camera's latest shot."""
        index_at = {pt: i for i, pt in enumerate(self.grid.points)}
        rows = []
        for pitch in self.grid.pitches:
            cells = []
            for yaw in self.grid.yaws:
                i = index_at.get((yaw, pitch))
                shots = self.cells.get(i, {}) if i is not None else {}
                cells.append(
                    {
                        "grid_index": i,
                        "yaw_deg": yaw,
                        "pitch_deg": pitch,
                        "current": i is not None and i == current_index,
                        "images": {lb: s.view(now_ms) for lb, s in sorted(shots.items())},
                    }
                )
            rows.append({"pitch_deg": pitch, "cells": cells})
        headings = [
            {"heading": h, "images": {lb: s.view(now_ms) for lb, s in sorted(shots.items())}}
            for h, shots in reversed(self.headings.items())
        ]
        return {
            "yaws": self.grid.yaws,
            "pitches": self.grid.pitches,
            "rows": rows,
            "labels": labels,
            "filled": sum(1 for c in self.cells.values() if c),
            "waypoints": len(self.grid.points),
            "headings": headings,
            "heading_history": list(reversed(self.heading_history)),
        }
