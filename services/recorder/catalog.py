"""Pure: the capture catalog as a projection of trigger, frame and stored events (no I/O)."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

from fgc_common.registry import EventType

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

log = logging.getLogger("fgc.recorder.catalog")

TRIGGER = EventType.CAMERA_TRIGGER
FRAME = EventType.CAMERA_FRAME
STORED = EventType.IMAGE_STORED
DELETED = EventType.RETENTION_DELETED
CAPTURE_TYPES = (TRIGGER, FRAME, STORED, DELETED)


@dataclass
class Frame:
    label: str
    frame_id: int
    spool_path: str
    width: int
    height: int
    pixel_format: str
    unix_ms: int
    event_id: str


@dataclass
class StoredFile:
    label: str
    path: str
    bytes: int
    width: int
    height: int
    unix_ms: int
    encode_ms: float
    thumbnail_path: str | None
    event_id: str
    sha256: str | None = None
    deleted: str | None = None  # why retention deleted it (max_age, min_free); None: on disk


@dataclass
class Capture:
    capture_id: str
    trigger_ms: int | None = None  # unix_ms of the trigger (None: the trigger was not recorded)
    yaw_deg: float | None = None
    pitch_deg: float | None = None
    grid_index: int | None = None
    labels_requested: list[str] | None = None
    trigger_event_id: str | None = None
    frames: dict[str, Frame] = field(default_factory=dict)  # by camera label
    files: dict[str, StoredFile] = field(default_factory=dict)

    @property
    def cameras(self) -> list[str]:
        return sorted(set(self.frames) | set(self.files))

    @property
    def complete(self) -> bool:
        """Triggered, at least one frame, and every frame stored as a file."""
        return self.trigger_ms is not None and bool(self.frames) and set(self.frames) <= set(self.files)

    @property
    def total_bytes(self) -> int:
        return sum(f.bytes for f in self.files.values())

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["frames"] = [asdict(f) for _, f in sorted(self.frames.items())]
        out["files"] = [asdict(f) for _, f in sorted(self.files.items())]
        out.update(cameras=self.cameras, complete=self.complete, total_bytes=self.total_bytes)
        return out


def project(events: Iterable[tuple[str, str, dict[str, Any]]]) -> dict[str, Capture]:
    """(type, event id, data) in arrival order -> captures by id, in order of first appearance.

    The first trigger of a capture id counts (the camera service ignores a repeated one); a later
    frame or stored event for the same label replaces the earlier one (a re-encode after a crash
    writes the same file name).
    """
    out: dict[str, Capture] = {}
    for event_type, event_id, data in events:
        cid = data.get("capture_id")
        if event_type not in CAPTURE_TYPES or not isinstance(cid, str):
            continue
        cap = out.setdefault(cid, Capture(cid))
        if event_type == TRIGGER:
            if cap.trigger_ms is None:
                cap.trigger_ms = data["unix_ms"]
                cap.yaw_deg = data["yaw_deg"]
                cap.pitch_deg = data["pitch_deg"]
                cap.grid_index = data.get("grid_index")
                cap.labels_requested = data.get("labels")
                cap.trigger_event_id = event_id
        elif event_type == FRAME:
            cap.frames[data["label"]] = Frame(
                data["label"],
                data["frame_id"],
                data["spool_path"],
                data["width"],
                data["height"],
                data["pixel_format"],
                data["unix_ms"],
                event_id,
            )
        elif event_type == DELETED:
            f = cap.files.get(data["label"])
            if f is not None and f.event_id == data["stored_event_id"]:
                f.deleted = data["reason"]
        else:
            cap.files[data["label"]] = StoredFile(
                data["label"],
                data["path"],
                data["bytes"],
                data["width"],
                data["height"],
                data["unix_ms"],
                data["encode_ms"],
                data.get("thumbnail_path"),
                event_id,
                data.get("sha256"),
            )
            if cap.yaw_deg is None:  # no trigger recorded: the stored event carries the position too
                cap.yaw_deg, cap.pitch_deg = data["yaw_deg"], data["pitch_deg"]
    return out
