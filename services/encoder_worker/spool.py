"""The spool file format (docs/spool-format.md): a pure reader/validator, naming rules, and a writer for tests.

Layout: the registry's SPOOL_MAGIC (FGCSPL02; the older SPOOL_MAGIC_V1, FGCSPL01, is still read), uint32 LE
header length N, N bytes of UTF-8 JSON header, then exactly header.payload_bytes of pixels (rows top to bottom,
no padding, Mono16 little-endian, RGB8 interleaved). A version-2 header names its `orientation`: `as_delivered`,
or `rot90ccw` (the pixels already rotated 90 deg CCW, `width` rows of `height` pixels; the camera-service writes
those); a version-1 file is always as delivered.
Final name <capture_id>.<label>.frame; writers use the hidden temporary .<capture_id>.<label>.frame.tmp.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from fgc_common import registry
from fgc_common.registry import ErrorCode
from fgc_common.schemas import loads_strict

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

log = logging.getLogger("fgc.encoder_worker.spool")

MAGIC = registry.SPOOL_MAGIC  # what writers write
MAGIC_V1 = registry.SPOOL_MAGIC_V1  # still read: as delivered, no orientation field
AS_DELIVERED, ROT90CCW = "as_delivered", "rot90ccw"
ORIENTATIONS = (AS_DELIVERED, ROT90CCW)
PREFIX_BYTES = registry.SPOOL_PREFIX_BYTES
MAX_HEADER_BYTES = 64 * 1024
SUFFIX = ".frame"
REJECTED_DIR = "rejected"

ID_RE = re.compile(registry.CAPTURE_ID_PATTERN)
LABEL_RE = re.compile(registry.LABEL_PATTERN)
NAME_RE = re.compile("^(" + registry.CAPTURE_ID_PATTERN[1:-1] + r")\.(" + registry.LABEL_PATTERN[1:-1] + r")\.frame$")

# pixel format -> (numpy dtype, samples per pixel)
FORMATS: dict[str, tuple[str, int]] = {
    "Mono8": ("u1", 1),
    "Mono16": ("<u2", 1),
    "RGB8": ("u1", 3),
    "BayerGR8": ("u1", 1),
    "BayerRG8": ("u1", 1),
    "BayerGB8": ("u1", 1),
    "BayerBG8": ("u1", 1),
}

_INT_FIELDS = ("width", "height", "unix_ms", "frame_id", "payload_bytes")
_OPT_INT_FIELDS = ("device_timestamp_ns", "system_timestamp_ns")
_NUM_FIELDS = ("yaw_deg", "pitch_deg")
_OPT_NUM_FIELDS = ("exposure_us", "gain_db")


class SpoolError(ValueError):
    """A spool file that cannot be used; `code` is the fgc.error code."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = str(code)  # a plain str also when given an ErrorCode member


@dataclass(frozen=True)
class SpoolFrame:
    header: dict[str, Any]
    pixels: bytes | memoryview  # a view into the spool file's bytes (parse copies nothing)
    orientation: str = AS_DELIVERED  # of the pixels; header width/height/pixel_format are the camera's

    @property
    def rotated(self) -> bool:
        """The pixels are already rotated 90 deg CCW (the stored orientation): encode them as they are."""
        return self.orientation == ROT90CCW

    @property
    def capture_id(self) -> str:
        return str(self.header["capture_id"])

    @property
    def label(self) -> str:
        return str(self.header["label"])

    @property
    def pixel_format(self) -> str:
        return str(self.header["pixel_format"])

    def array(self) -> np.ndarray:
        """The pixels as stored, native byte order: (height, width) or (height, width, 3) as delivered,
        (width, height[, 3]) when already rotated."""
        dtype, spp = FORMATS[self.pixel_format]
        h, w = self.header["height"], self.header["width"]
        if self.rotated:
            h, w = w, h
        arr = np.frombuffer(self.pixels, dtype=np.dtype(dtype))
        arr = arr.reshape((h, w, spp) if spp > 1 else (h, w))
        return arr.astype(arr.dtype.newbyteorder("="), copy=False)

    def header_only(self) -> SpoolFrame:
        """The same frame without its pixels: what the writer stage keeps once the mapping is closed."""
        return replace(self, pixels=b"")


def file_name(capture_id: str, label: str) -> str:
    return f"{capture_id}.{label}{SUFFIX}"


def temp_name(capture_id: str, label: str) -> str:
    return f".{capture_id}.{label}{SUFFIX}.tmp"


def parse_name(name: str) -> tuple[str, str] | None:
    """(capture_id, label) of a final spool file name, None for temp files and anything else."""
    m = NAME_RE.match(name)
    return (m.group(1), m.group(2)) if m else None


def frame_bytes(width: int, height: int, pixel_format: str) -> int:
    dtype, spp = FORMATS[pixel_format]
    return width * height * spp * np.dtype(dtype).itemsize


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return (isinstance(v, (int, float))) and not isinstance(v, bool)


def _number_field_problem(h: dict[str, Any]) -> str | None:
    """What is wrong with the header's integer and number fields (the optional ones may be absent or null)."""
    for key in (*_INT_FIELDS, *(k for k in _OPT_INT_FIELDS if h.get(k) is not None)):
        if not _is_int(h[key]) or h[key] < 0:
            return f"{key} must be a non-negative integer, got {h[key]!r}"
    for key in (*_NUM_FIELDS, *(k for k in _OPT_NUM_FIELDS if h.get(k) is not None)):
        if not _is_num(h[key]):
            return f"{key} must be a number, got {h[key]!r}"
    return None


def validate_header(h: Any) -> dict[str, Any]:
    """Check every field the encoder relies on; raises SpoolError('spool.bad_header', ...)."""

    def bad(msg: str) -> SpoolError:
        return SpoolError(ErrorCode.SPOOL_BAD_HEADER, msg)

    if not isinstance(h, dict):
        raise bad("header is not a JSON object")
    for key in ("capture_id", "label", "pixel_format", *_INT_FIELDS, *_NUM_FIELDS):
        if key not in h:
            raise bad(f"header lacks {key!r}")
    if not isinstance(h["capture_id"], str) or not ID_RE.match(h["capture_id"]):
        raise bad(f"capture_id {h['capture_id']!r} does not match {ID_RE.pattern}")
    if not isinstance(h["label"], str) or not LABEL_RE.match(h["label"]):
        raise bad(f"label {h['label']!r} does not match {LABEL_RE.pattern}")
    if h["pixel_format"] not in FORMATS:
        raise bad(f"unsupported pixel_format {h['pixel_format']!r}")
    problem = _number_field_problem(h)
    if problem:
        raise bad(problem)
    if not (1 <= h["width"] <= 65535 and 1 <= h["height"] <= 65535):
        raise bad(f"width x height {h['width']}x{h['height']} out of range 1..65535")
    expected = frame_bytes(h["width"], h["height"], h["pixel_format"])
    if h["payload_bytes"] != expected:
        raise bad(
            f"payload_bytes {h['payload_bytes']} != {expected} for {h['width']}x{h['height']} {h['pixel_format']}"
        )
    return h


def parse(buf: bytes | memoryview, name: str | None = None) -> SpoolFrame:
    """Bytes of a spool file (bytes, or a memoryview of a mapping) -> SpoolFrame, or SpoolError naming
    what is wrong. Pure. The frame's pixels are a view into `buf`, not a copy.

    With `name` (the file's base name), the header's capture_id/label must match it.
    """
    data = memoryview(buf).cast("B")  # slices of a view copy nothing; bytes(...) only for the small prefix
    if len(data) < PREFIX_BYTES:
        raise SpoolError(ErrorCode.SPOOL_TRUNCATED, f"{len(data)} bytes is shorter than the {PREFIX_BYTES}-byte prefix")
    magic = bytes(data[:8])
    if magic not in (MAGIC, MAGIC_V1):
        raise SpoolError(ErrorCode.SPOOL_BAD_MAGIC, f"magic {magic!r} is not {MAGIC!r} nor {MAGIC_V1!r}")
    n = int.from_bytes(data[8:12], "little")
    if n > MAX_HEADER_BYTES:
        raise SpoolError(ErrorCode.SPOOL_BAD_HEADER, f"header length {n} exceeds {MAX_HEADER_BYTES}")
    if len(data) < PREFIX_BYTES + n:
        raise SpoolError(ErrorCode.SPOOL_TRUNCATED, f"header of {n} bytes cut off at {len(data) - PREFIX_BYTES}")
    try:
        header = loads_strict(bytes(data[PREFIX_BYTES : PREFIX_BYTES + n]).decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise SpoolError(ErrorCode.SPOOL_BAD_HEADER, f"header is not valid UTF-8 JSON: {exc}") from None
    validate_header(header)
    orientation = _orientation(header, magic)
    pixels = data[PREFIX_BYTES + n :]
    if len(pixels) != header["payload_bytes"]:
        code = ErrorCode.SPOOL_TRUNCATED if len(pixels) < header["payload_bytes"] else ErrorCode.SPOOL_BAD_PAYLOAD
        raise SpoolError(code, f"{len(pixels)} pixel bytes, header says {header['payload_bytes']}")
    if name is not None and name != file_name(header["capture_id"], header["label"]):
        raise SpoolError(
            ErrorCode.SPOOL_BAD_HEADER, f"file {name!r} holds capture {header['capture_id']!r} of {header['label']!r}"
        )
    return SpoolFrame(header, pixels, orientation)


def _orientation(header: dict[str, Any], magic: bytes) -> str:
    """Version 2 must name its orientation; version 1 (before the field) is as delivered and must not."""
    value = header.get("orientation")
    if magic == MAGIC_V1:
        if value is not None:
            raise SpoolError(ErrorCode.SPOOL_BAD_HEADER, f"a {MAGIC_V1!r} header has no orientation, got {value!r}")
        return AS_DELIVERED
    if value not in ORIENTATIONS:
        raise SpoolError(ErrorCode.SPOOL_BAD_HEADER, f"orientation must be one of {ORIENTATIONS}, got {value!r}")
    return str(value)


def serialize(header: dict[str, Any], pixels: bytes) -> bytes:
    """Header + pixels -> the spool bytes (no validation: tests use it to build broken files too); a
    header with an orientation is version 2, one without version 1 (as the camera-service wrote before)."""
    text = json_bytes(header)
    magic = MAGIC if "orientation" in header else MAGIC_V1
    return magic + len(text).to_bytes(4, "little") + text + bytes(pixels)


def json_bytes(obj: Any) -> bytes:
    import json

    return json.dumps(obj, separators=(",", ":")).encode("utf-8")


def write(spool_dir: str | os.PathLike[str], header: dict[str, Any], pixels: bytes) -> Path:
    """Write a spool file the way the camera-service does: hidden temp, fsync, rename. For tests and tools."""
    d = Path(spool_dir)
    d.mkdir(parents=True, exist_ok=True)
    final = d / file_name(header["capture_id"], header["label"])
    tmp = d / temp_name(header["capture_id"], header["label"])
    with open(tmp, "wb") as f:
        f.write(serialize(header, pixels))
        f.flush()
        os.fsync(f.fileno())
    os.rename(tmp, final)
    return final


def make_header(capture_id: str, label: str, pixels: np.ndarray, pixel_format: str, **fields: Any) -> dict[str, Any]:
    """A complete header for an array (tests, benchmarks); extra fields override the defaults."""
    h, w = pixels.shape[:2]
    header: dict[str, Any] = {
        "capture_id": capture_id,
        "label": label,
        "width": int(w),
        "height": int(h),
        "pixel_format": pixel_format,
        "unix_ms": 1_700_000_000_000,
        "yaw_deg": 0.0,
        "pitch_deg": 0.0,
        "frame_id": 0,
        "device_timestamp_ns": 0,
        "system_timestamp_ns": 0,
        "exposure_us": 2000.0,
        "gain_db": 0.0,
        "payload_bytes": frame_bytes(int(w), int(h), pixel_format),
        "serial": "TEST",
    }
    header.update(fields)
    return header


def rotated_file(
    capture_id: str, label: str, pixels: np.ndarray, pixel_format: str, **fields: Any
) -> tuple[dict[str, Any], bytes]:
    """(header, payload) of a version-2 file holding `pixels` (as delivered) rotated 90 deg CCW, the way
    the camera-service writes it (tests, benchmarks)."""
    from .imaging import rotate_ccw

    header = make_header(capture_id, label, pixels, pixel_format, orientation=ROT90CCW, **fields)
    return header, pixel_bytes(rotate_ccw(pixels), pixel_format)


def pixel_bytes(pixels: np.ndarray, pixel_format: str) -> bytes:
    """An array as spool payload bytes (Mono16 little-endian)."""
    dtype, _ = FORMATS[pixel_format]
    return np.ascontiguousarray(pixels, dtype=np.dtype(dtype)).tobytes()
