"""The [camera_service] table as a typed model: what the C++ camera-service accepts, key by key.

The C++ service validates the TOML (as JSON, with its FGC_* overrides written in) once against the JSON
Schema rendered from this model (`schemas/config/camera_service.json`, built into the service), and reads
it into structs generated from it (`generated/config_model.hpp`), both by `make generate`: one contract
for both languages, unknown keys refused by both. Checks a schema cannot state (unique labels and device
ids) are done here and in the C++ alike.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from fgc_common import registry
from fgc_common.config import Section

# commands expire (docs/events.md): the default max age of a trigger is its kind's expiry in the registry
TRIGGER_EXPIRY_MS = (registry.kind(registry.EventType.CAMERA_TRIGGER).expiry_s or 0) * 1000

PixelFormat = Literal["Mono8", "Mono16", "BayerGR8", "BayerRG8", "BayerGB8", "BayerBG8", "RGB8"]


class CameraSettings(Section):
    label: str = Field(
        pattern=registry.LABEL_PATTERN,
        description="camera name: a topic segment and part of file names; not 'cmd' (fgc/<rig>/camera/cmd/...)",
        json_schema_extra={"not": {"const": registry.LABEL.reserved[0]}},
    )
    device_id: str = Field(
        min_length=1, max_length=128, description="IPv4 address, serial number, user id or Aravis device id"
    )
    pixel_format: PixelFormat = Field(description="GenICam PixelFormat the camera delivers and the spool holds")
    width: int = Field(ge=1, le=65535, strict=True, description="pixels; must be accepted exactly")
    height: int = Field(ge=1, le=65535, strict=True, description="pixels; must be accepted exactly")
    offset_x: int = Field(0, ge=0, le=65535, strict=True, description="ROI offset, pixels")
    offset_y: int = Field(0, ge=0, le=65535, strict=True, description="ROI offset, pixels")
    exposure_us: float = Field(10000.0, ge=1.0, le=1.0e8, allow_inf_nan=False, description="ExposureTime, us")
    gain_db: float = Field(0.0, ge=-100.0, le=100.0, allow_inf_nan=False, description="SFNC Gain, dB")
    packet_size: int = Field(
        1400, ge=576, le=9000, strict=True, description="GevSCPSPacketSize, bytes; at most the path MTU minus 28"
    )
    inter_packet_delay: int = Field(
        0, ge=0, le=1_000_000_000, strict=True, description="GevSCPD, device ticks (several cameras on one link)"
    )
    frame_timeout_ms: int = Field(3000, ge=10, le=600_000, strict=True, description="trigger -> buffer, ms")

    @model_validator(mode="after")
    def _label_not_reserved(self) -> CameraSettings:
        if self.label == "cmd":
            raise ValueError("label 'cmd' is reserved (it would collide with fgc/<rig>/camera/cmd/trigger)")
        return self


class CameraServiceSettings(Section):
    spool_dir: str = Field("run/spool", min_length=1, description="where whole frames wait for the encoder")
    schema_dir: str = Field(
        "schemas", min_length=1, description="envelope.json and events/ (the config schemas are built in)"
    )
    spool_max_bytes: int = Field(
        1 << 30, ge=1, le=1 << 50, strict=True, description="byte quota of the spool; a frame past it is refused"
    )
    trigger_max_age_ms: int = Field(
        TRIGGER_EXPIRY_MS,
        ge=100,
        le=3_600_000,
        strict=True,
        description="a trigger whose envelope time is further from now (either way) is refused: input.expired",
    )
    stream_buffers: int = Field(
        4,
        ge=1,
        le=64,
        strict=True,
        description="frame buffers of each camera's stream, each of the payload size; RSS grows by this x frame "
        "per camera. A capture holds one buffer at a time, so 2 leaves one spare for a late frame; when none is "
        "free the frame is dropped, counted as an underrun (status stats.underruns) and the capture reported "
        "(camera.timeout)",
    )
    packet_socket: bool = Field(
        False,
        strict=True,
        description="true = let Aravis receive GigE Vision stream packets on an AF_PACKET socket with a mapped "
        "ring (a little less CPU per packet, about 32 MiB of RSS per camera, only with CAP_NET_RAW). Off by "
        "default: Aravis 0.8 attaches the ring's packet filter only after the socket exists, so traffic already on "
        "the interface (another camera's stream) can reach the ring first and set its frame counter, after which "
        "the camera's own frames are discarded as late. false = a plain UDP socket on the stream's own port, "
        "with a receive buffer of four frames (at least 4 MiB; the kernel caps it at net.core.rmem_max)",
    )
    cameras: list[CameraSettings] = Field(min_length=1, max_length=4, description="one to four cameras")

    @model_validator(mode="after")
    def _unique(self) -> CameraServiceSettings:
        for key in ("label", "device_id"):
            values = [getattr(c, key) for c in self.cameras]
            dup = sorted({v for v in values if values.count(v) > 1})
            if dup:
                raise ValueError(f"duplicate camera {key}: {', '.join(dup)}")
        return self
