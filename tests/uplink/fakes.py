"""In-memory stand-ins of the site's two links for the uplink's shell tests (the fleet tests use the real
ones): they keep what was shipped by key as the site would, and fail on demand like a cut link."""

from __future__ import annotations

import json
from pathlib import Path

import psycopg

from fgc_common.clock import rfc3339_ms
from fgc_common.envelope import make_envelope
from recorder.classify import EventRow
from recorder.store import EventStore
from uplink.core import copy_text, staging_row
from uplink.s3_link import LinkDown, PutResult


class SitePg:
    def __init__(self) -> None:
        self.events: dict[str, str] = {}  # event id -> type
        self.progress: dict[str, int] = {}
        self.down = False
        self.batches: list[tuple[str, list[int]]] = []

    def connect(self) -> dict[str, int]:
        if self.down:
            raise psycopg.OperationalError("connection refused")
        return {"events": 0, "telemetry": 0, **self.progress}

    def stage(self, rows) -> bytes:
        return copy_text(staging_row("fake", r) for r in rows)

    def ship(self, lane, rows, block=None) -> int:
        if block is not None:  # what the real link COPYs: one line a stored row, in order
            assert [line.split(b"\t")[1].decode() for line in block.splitlines()] == [r.id for r in rows]
        if self.down:
            raise psycopg.OperationalError("server closed the connection unexpectedly")
        new = 0
        for r in rows:
            if r.id not in self.events:
                self.events[r.id] = r.type
                new += 1
        self.progress[lane] = max(self.progress.get(lane, 0), rows[-1].pos)
        self.batches.append((lane, [r.pos for r in rows]))
        return new

    def close(self) -> None:
        pass


class SiteS3:
    def __init__(self) -> None:
        self.objects: dict[str, tuple[bytes, str]] = {}
        self.down = False
        self.puts: list[str] = []

    def probe(self) -> None:
        if self.down:
            raise LinkDown("connection refused")

    def put(self, key: str, body: bytes, sha: str, part: str) -> PutResult:
        import hashlib

        if self.down:
            raise LinkDown("connection reset")
        self.puts.append(key)
        if hashlib.sha256(body).hexdigest() != sha:
            return PutResult("bad_digest", "BadDigest")
        if key in self.objects:
            return PutResult("existed") if self.objects[key][1] == sha else PutResult("conflict", "other")
        self.objects[key] = (body, sha)
        return PutResult("done")


class RigStore:
    """A recorder store with events and catalogued images, written by the recorder's own EventStore."""

    def __init__(self, root: Path, rig: str = "rig1") -> None:
        self.root = root
        self.rig = rig
        self.db = root / "events.sqlite"
        self.data = root / "data"
        self.store = EventStore(self.db)
        self.store.open()
        self.seq = 0

    def add(self, type_: str, data: dict, source: str = "x", capture_id: str | None = None) -> dict:
        self.seq += 1
        env = make_envelope(f"fgc/{self.rig}/{source}", type_, data, self.seq)
        row = EventRow(env["id"], type_, env["source"], self.seq, env["time"], 0, 0, "t", False, capture_id,
                       json.dumps(env).encode())  # fmt: skip
        with self.store.transaction():
            self.store.insert_events([row])
        return env

    def image(self, n: int, thumb: bool = True, content: bytes | None = None) -> dict:
        import hashlib

        name = f"{1765593940000 + n}"
        d = self.data / "cam0"
        d.mkdir(parents=True, exist_ok=True)
        body = content or f"jxl {n}".encode()
        (d / f"{name}.jxl").write_bytes(f"jxl {n}".encode())
        if thumb:
            (d / f"{name}.thumb.jpg").write_bytes(f"thumb {n}".encode())
        data = {"capture_id": f"c{n}", "label": "cam0", "path": str(d / f"{name}.jxl"), "unix_ms": 1765593940000 + n,
                "yaw_deg": 0.0, "pitch_deg": 0.0, "width": 4, "height": 4, "bytes": len(body), "encode_ms": 1.0,
                "sha256": hashlib.sha256(body).hexdigest(),
                "thumbnail_path": str(d / f"{name}.thumb.jpg") if thumb else None}  # fmt: skip
        env = self.add("fgc.image.stored.v1", data, "encoder_worker", f"c{n}")
        (d / f"{name}.json").write_text(json.dumps(env))
        return env

    def telemetry(self, n: int) -> None:
        axis = {"state": "idle", "counts": 0, "degrees": 0.0, "flags": 0, "standstill": True, "fault": False}
        for _ in range(n):
            self.add("fgc.motor.telemetry.v1", {"yaw": axis, "pitch": axis, "unix_ms": 1}, "motor_gateway")

    def now(self) -> str:
        return rfc3339_ms()
