"""Fixtures of the camera-service integration tests: fake cameras, the built binary started against a
real Mosquitto, a trigger helper, spool-file reading, schema validation of every received event."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from referencing import Registry, Resource

from tests.harness.broker import REPO

from . import pattern

# FGC_CAMERA_SERVICE_BIN runs the tests against another build (e.g. a sanitizer build).
BINARY = Path(os.environ.get("FGC_CAMERA_SERVICE_BIN") or REPO / "build" / "camera_service" / "fgc-camera-service")
SCHEMAS = REPO / "schemas"
GI_PYTHON = "/usr/bin/python3"
TRIGGER = "fgc.camera.trigger.v1"
RIG = "rig1"


def read_spool(path: str | Path) -> tuple[dict, bytes]:
    """docs/spool-format.md: 'FGCSPL02', uint32 LE header length, JSON header, payload_bytes of pixels."""
    raw = Path(path).read_bytes()
    assert raw[:8] == b"FGCSPL02", f"{path}: bad magic"
    (n,) = struct.unpack("<I", raw[8:12])
    header = json.loads(raw[12 : 12 + n].decode("utf-8"))
    pixels = raw[12 + n :]
    assert len(pixels) == header["payload_bytes"], (
        f"{path}: {len(pixels)} bytes of pixels, header says {header['payload_bytes']}"
    )
    return header, pixels


class Schemas:
    """jsonschema validators for the envelope and every event type, from the repository's schema files."""

    def __init__(self) -> None:
        self.envelope = json.loads((SCHEMAS / "envelope.json").read_text())
        self.types = {p.stem: json.loads(p.read_text()) for p in (SCHEMAS / "events").glob("*.json")}
        resources = [(s["$id"], Resource.from_contents(s)) for s in [self.envelope, *self.types.values()]]
        self.registry = Registry().with_resources(resources)

    def validate(self, message: dict) -> None:
        jsonschema.Draft202012Validator(self.envelope, registry=self.registry).validate(message)
        jsonschema.Draft202012Validator(self.types[message["type"]], registry=self.registry).validate(message["data"])


@pytest.fixture(scope="session")
def schemas() -> Schemas:
    return Schemas()


@pytest.fixture(scope="session")
def reference_tables(tmp_path_factory) -> dict[str, Any]:
    """Colour tables learnt from frames an independent gi client captured on its own fake camera."""
    from tests.harness.fake_cameras import skip_reason, start_fake_cameras

    if skip_reason():
        pytest.skip(skip_reason())
    if subprocess.run([GI_PYTHON, "-c", "import gi; gi.require_version('Aravis', '0.8')"]).returncode != 0:
        pytest.skip("system python3 with gi + Aravis 0.8 (python3-gi, gir1.2-aravis-0.8) not available")
    out = tmp_path_factory.mktemp("gi-reference")
    cams = start_fake_cameras(1, first=29, serial_prefix="FGC-REF-")
    tables: dict[str, Any] = {}
    try:
        for fmt in ("Mono8", "Mono16", "BayerGR8", "BayerRG8", "BayerGB8", "BayerBG8", "RGB8"):
            w, h = 512, 2
            raw_path = out / f"{fmt}.raw"
            r = subprocess.run(
                [
                    GI_PYTHON,
                    str(Path(__file__).with_name("gi_reference.py")),
                    cams[0].host,
                    fmt,
                    str(w),
                    str(h),
                    str(pattern.REFERENCE_EXPOSURE_US),
                    str(raw_path),
                ],
                capture_output=True,
                text=True,
                timeout=90,  # a hang guard beyond the script's own bound (10 triggers x 3 s), which says more
            )
            assert r.returncode == 0, r.stderr
            info = json.loads(r.stdout)
            raw = raw_path.read_bytes()
            if fmt in ("Mono8", "Mono16"):
                # the formula in pattern.py must be what Aravis delivered to the independent client
                got = pattern.as_array(raw, fmt, w, h)
                assert (got == pattern.mono_formula(fmt, info["frame_id"], w, h)).all(), f"{fmt} formula is wrong"
                tables[fmt] = None
            else:
                tables[fmt] = pattern.learn_table(raw, fmt, w, h, info["frame_id"])
    finally:
        cams.stop_all()
    return tables


def camera_entry(label: str, host: str, fmt: str, width: int, height: int, **extra: Any) -> dict[str, Any]:
    entry = {
        "label": label,
        "device_id": host,
        "pixel_format": fmt,
        "width": width,
        "height": height,
        "offset_x": 0,
        "offset_y": 0,
        "exposure_us": pattern.REFERENCE_EXPOSURE_US,
        "gain_db": 0.0,
        "packet_size": 1400,
        "inter_packet_delay": 0,
        "frame_timeout_ms": 2000,
    }
    entry.update(extra)
    return entry


@dataclass
class CameraRig:
    cams: Any
    config: Path
    spool: Path
    probe: Any
    stack: Any
    entries: list[dict]
    schemas: Schemas

    def start_service(self):
        return self.stack.start("camera_service", command=[str(BINARY), "--config", str(self.config)])

    @property
    def labels(self) -> list[str]:
        return [e["label"] for e in self.entries]

    def trigger(
        self, capture_id: str, labels: list[str] | None = None, yaw: float = 12.5, pitch: float = -4.25
    ) -> dict:
        data: dict[str, Any] = {
            "capture_id": capture_id,
            "unix_ms": int(time.time() * 1000),
            "yaw_deg": yaw,
            "pitch_deg": pitch,
        }
        if labels is not None:
            data["labels"] = labels
        env = self.probe.send(f"fgc/{RIG}/camera/cmd/trigger", TRIGGER, data)
        return env

    def frames(self, capture_id: str | None = None, label: str | None = None) -> list:
        return [
            m
            for m in self.probe.of_type("fgc.camera.frame.v1")
            if (capture_id is None or m.data["capture_id"] == capture_id)
            and (label is None or m.data["label"] == label)
        ]

    def errors(self, capture_id: str | None = None, code: str | None = None) -> list:
        return [
            m
            for m in self.probe.of_type("fgc.error.v1")
            if (capture_id is None or m.data.get("capture_id") == capture_id)
            and (code is None or m.data["code"] == code)
        ]

    def wait_frames(self, capture_id: str, count: int, timeout: float = 10.0) -> list:
        return self.probe.wait_for(
            lambda _: (lambda f: f if len(f) >= count else None)(self.frames(capture_id)),
            timeout,
            f"{count} frame events for {capture_id}",
        )

    def status(self, label: str) -> dict | None:
        msgs = self.probe.on_topic(f"fgc/{RIG}/camera/{label}/status")
        return msgs[-1].data if msgs else None

    def wait_status(self, label: str, online: bool, timeout: float = 20.0, after: float = 0.0) -> dict:
        topic = f"fgc/{RIG}/camera/{label}/status"

        def check(_msgs):
            hits = [m for m in self.probe.on_topic(topic) if m.at >= after and m.data["online"] is online]
            return hits[-1].data if hits else None

        return self.probe.wait_for(check, timeout, f"{label} status online={online}")

    def assert_all_valid(self) -> int:
        """Every message the service published validates against its schema. Returns how many."""
        mine = [
            m
            for m in self.probe.messages
            if not m.topic.endswith("/cmd/trigger") and m.json.get("source") == f"fgc/{RIG}/camera_service"
        ]
        for m in mine:
            self.schemas.validate(m.json)
        return len(mine)


@pytest.fixture
def camera_rig(fake_cameras, rig_config, stack, probe, schemas, tmp_path):
    """camera_rig(formats, width=..., height=..., loss_per_thousand=0, first=11, service={...}) -> CameraRig, all
    online; `service` holds extra [camera_service] keys, any other keyword goes into every camera's table."""
    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built (cmake --build build/camera_service)")

    def make(
        formats: list[str],
        width: int = 640,
        height: int = 480,
        loss_per_thousand: int = 0,
        first: int = 11,
        service: dict[str, Any] | None = None,
        **camera_extra: Any,
    ) -> CameraRig:
        cams = fake_cameras(len(formats), first=first, loss_per_thousand=loss_per_thousand)
        entries = [
            camera_entry(f"cam{i}", c.host, fmt, width, height, **camera_extra)
            for i, (c, fmt) in enumerate(zip(cams, formats))
        ]
        config = rig_config(
            camera_service={**(service or {}), "cameras": entries}, logging={"level": "INFO", "format": "text"}
        )
        spool = tmp_path / "run" / "spool"
        rig = CameraRig(cams, config, spool, probe, stack(config), entries, schemas)
        rig.start_service()
        for e in entries:
            rig.wait_status(e["label"], True, timeout=20)
        return rig

    return make
