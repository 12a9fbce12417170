"""The pure encode path: a spool frame -> rotated JPEG XL bytes + JPEG thumbnail + the facts to announce.

No I/O; the clocks are injected so encode_ms and the start stamp are testable. Bayer mosaics are
always stored lossless as a single-channel image (a lossy codec smears the CFA pattern, libjxl #4282)
and the stored pixel format names the pattern after rotation.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, wait
from dataclasses import dataclass
from typing import Any

import imagecodecs
import numpy as np

from .imaging import BAYER, bayer_after_rot90_ccw, rotate_ccw, thumbnail
from .outbox import sha256
from .spool import SpoolFrame

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

log = logging.getLogger("fgc.encoder_worker.encode")

BITS = {"Mono8": 8, "Mono16": 16, "RGB8": 8, **dict.fromkeys(BAYER, 8)}


@dataclass(frozen=True)
class EncoderSettings:
    lossless: bool = True
    effort: int = 3
    distance: float = 1.0
    threads: int = 2
    thumbnail_px: int = 256
    thumbnail_quality: int = 80

    @classmethod
    def from_config(cls, cfg: Any) -> EncoderSettings:
        return cls(
            lossless=cfg.lossless,
            effort=cfg.effort,
            distance=cfg.distance,
            threads=cfg.threads,
            thumbnail_px=cfg.thumbnail_px,
            thumbnail_quality=cfg.thumbnail_quality,
        )

    def lossless_for(self, pixel_format: str) -> bool:
        return self.lossless or pixel_format in BAYER

    def jxl_params(self, pixel_format: str) -> dict[str, Any]:
        """imagecodecs.jpegxl_encode keyword arguments for one pixel format."""
        params: dict[str, Any] = {
            "effort": self.effort,
            "bitspersample": BITS[pixel_format],
            "numthreads": self.threads or None,
        }
        if self.lossless_for(pixel_format):
            params["lossless"] = True
        else:
            # imagecodecs encodes losslessly unless a distance is given: give it explicitly
            params["lossless"] = False
            params["distance"] = self.distance
        return params


@dataclass(frozen=True)
class Encoded:
    jxl: bytes
    thumbnail: bytes | None
    width: int  # of the stored, rotated image
    height: int
    pixel_format: str  # of the stored image (a Bayer pattern after rotation)
    source_pixel_format: str
    lossless: bool
    effort: int
    distance: float | None
    encode_ms: float
    started_unix_ms: int | None = None  # wall clock when the encode began (a stage of the pipeline's latency)


class EncodeError(Exception):
    """libjxl or the JPEG encoder refused a frame that passed the spool checks."""


def _wall_ms() -> int:
    return time.time_ns() // 1_000_000


def make_thumbnail(rotated: np.ndarray, stored_format: str, settings: EncoderSettings) -> bytes:
    """The JPEG thumbnail of the rotated frame; EncodeError when the JPEG encoder refuses it."""
    try:
        small = thumbnail(rotated, stored_format, settings.thumbnail_px)
        return bytes(imagecodecs.jpeg8_encode(small, level=settings.thumbnail_quality))
    except Exception as exc:
        raise EncodeError(f"thumbnail jpeg8_encode: {exc}") from exc


def encode_frame(
    frame: SpoolFrame,
    settings: EncoderSettings,
    clock: Callable[[], float] = time.perf_counter,
    wall_ms: Callable[[], int] = _wall_ms,
    side: Executor | None = None,
) -> Encoded:
    """JPEG XL and thumbnail of one frame. With `side`, the thumbnail is made there while libjxl encodes
    (it reads the same pixels; libjxl releases the GIL), and this waits for it before it returns or raises."""
    fmt = frame.pixel_format
    started = wall_ms()
    t0 = clock()
    # the camera-service writes the frame rotated already (spool version 2); an older file is rotated here
    rotated = frame.array() if frame.rotated else rotate_ccw(frame.array())
    params = settings.jxl_params(fmt)
    stored_format = fmt_after(fmt, frame)
    thumbing: Future[bytes] | None = None
    if settings.thumbnail_px > 0 and side is not None:
        thumbing = side.submit(make_thumbnail, rotated, stored_format, settings)
    try:
        jxl = bytes(imagecodecs.jpegxl_encode(rotated, **params))
    except Exception as exc:
        raise EncodeError(f"jpegxl_encode({fmt}, {params}): {exc}") from exc
    finally:
        if thumbing is not None:
            wait([thumbing])  # nothing reads the pixels once this returns
    encode_ms = (clock() - t0) * 1000.0
    thumb = None
    if thumbing is not None:
        thumb = thumbing.result()
    elif settings.thumbnail_px > 0:
        thumb = make_thumbnail(rotated, stored_format, settings)
    h, w = rotated.shape[:2]
    lossless = params["lossless"]
    return Encoded(
        jxl=jxl,
        thumbnail=thumb,
        width=int(w),
        height=int(h),
        pixel_format=stored_format,
        source_pixel_format=fmt,
        lossless=lossless,
        effort=settings.effort,
        distance=None if lossless else settings.distance,
        encode_ms=max(0.0, encode_ms),
        started_unix_ms=started,
    )


def encode_hashing(frame: SpoolFrame, settings: EncoderSettings, hasher: Executor) -> tuple[Encoded, str]:
    """encode_frame, with the sha256 of the source pixels and then the thumbnail made on `hasher`
    meanwhile: at effort 1 libjxl keeps about one core busy, and hashing 5-12 MB costs 3-10 ms and
    the thumbnail 0.3-1.3 ms that would otherwise come on top. Returns (encoded, hex digest); waits for
    both also when the encode fails, so nothing reads the pixels once this returns."""
    hashing = hasher.submit(sha256, frame.pixels)  # hashlib releases the GIL for large buffers
    try:
        enc = encode_frame(frame, settings, side=hasher)
    finally:
        digest = hashing.result()
    return enc, digest


def fmt_after(fmt: str, frame: SpoolFrame) -> str:
    """The pixel format of the rotated image: Bayer phases change with the source width's parity."""
    return bayer_after_rot90_ccw(fmt, frame.header["width"]) if fmt in BAYER else fmt


def stored_event(
    frame: SpoolFrame, enc: Encoded, path: str, thumb_path: str | None, worker: str | None = None
) -> dict[str, Any]:
    """The fgc.image.stored.v1 data (the CamEvent) for one encoded frame."""
    h = frame.header
    data: dict[str, Any] = {
        "capture_id": h["capture_id"],
        "label": h["label"],
        "path": path,
        "unix_ms": h["unix_ms"],
        "yaw_deg": h["yaw_deg"],
        "pitch_deg": h["pitch_deg"],
        "width": enc.width,
        "height": enc.height,
        "bytes": len(enc.jxl),
        "encode_ms": round(enc.encode_ms, 3),
        "pixel_format": enc.pixel_format,
        "source_pixel_format": enc.source_pixel_format,
        "lossless": enc.lossless,
        "effort": enc.effort,
        "thumbnail_path": thumb_path,
        "frame_id": h["frame_id"],
    }
    if enc.distance is not None:
        data["distance"] = enc.distance
    if enc.started_unix_ms is not None:
        data["encode_started_unix_ms"] = enc.started_unix_ms
    if worker:
        data["worker"] = worker
    return data
