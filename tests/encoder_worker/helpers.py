"""Test helpers: decode a .jxl with the independent djxl binary (libjxl-tools) into a numpy array,
build frames and spool files, and read Netpbm output without any codec library."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from encoder_worker import spool

DJXL = shutil.which("djxl") or "/usr/bin/djxl"

needs_djxl = pytest.mark.skipif(not Path(DJXL).exists(), reason="djxl (libjxl-tools) not installed")


def read_pnm(path: Path) -> np.ndarray:
    """P5 (gray) / P6 (RGB), maxval 255 or 65535 (16-bit big-endian), as (h, w) or (h, w, 3)."""
    data = Path(path).read_bytes()
    fields: list[bytes] = []
    pos = 0
    while len(fields) < 4:
        while data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while not data[end : end + 1].isspace():
            end += 1
        fields.append(data[pos:end])
        pos = end
    pos += 1  # the single whitespace after maxval
    magic, w, h, maxval = fields[0], int(fields[1]), int(fields[2]), int(fields[3])
    channels = {b"P5": 1, b"P6": 3}[magic]
    dtype = ">u2" if maxval > 255 else "u1"
    arr = np.frombuffer(data, dtype=dtype, count=w * h * channels, offset=pos)
    arr = arr.reshape((h, w, channels) if channels == 3 else (h, w))
    return arr.astype(np.uint16 if maxval > 255 else np.uint8)


def djxl_decode(jxl: Path, workdir: Path) -> np.ndarray:
    """Decode with djxl (a different libjxl build than imagecodecs') to PGM/PPM, then parse it here."""
    for ext in (".pgm", ".ppm"):
        out = Path(workdir) / (Path(jxl).stem + ext)
        r = subprocess.run([DJXL, str(jxl), str(out)], capture_output=True, text=True, timeout=60)
        if r.returncode == 0:
            img = read_pnm(out)
            # djxl writes gray images to .ppm too (as 3 equal channels) and colour ones to .pgm refuses
            if ext == ".pgm" or img.ndim == 3:
                return img
    raise AssertionError(f"djxl could not decode {jxl}: {r.stderr}")


def asymmetric(h: int, w: int, dtype=np.uint8, channels: int = 0, seed: int = 0) -> np.ndarray:
    """A test image with no symmetry: random noise plus a marked top-left corner."""
    rng = np.random.default_rng(seed)
    top = np.iinfo(dtype).max
    shape = (h, w, channels) if channels else (h, w)
    img = rng.integers(0, top, shape, dtype=dtype, endpoint=True)
    img[0, 0] = top
    return img


def write_frame(
    spool_dir: Path, capture_id: str, label: str, img: np.ndarray, pixel_format: str, **fields
) -> tuple[Path, dict]:
    header = spool.make_header(capture_id, label, img, pixel_format, **fields)
    path = spool.write(spool_dir, header, spool.pixel_bytes(img, pixel_format))
    return path, header


def frame_event(path: Path, header: dict) -> dict:
    """fgc.camera.frame.v1 data for a spool file, as the camera-service publishes it."""
    keys = (
        "capture_id",
        "label",
        "width",
        "height",
        "pixel_format",
        "unix_ms",
        "yaw_deg",
        "pitch_deg",
        "frame_id",
        "device_timestamp_ns",
        "system_timestamp_ns",
        "exposure_us",
        "gain_db",
        "payload_bytes",
        "serial",
    )
    return {"spool_path": str(path), **{k: header[k] for k in keys if k in header}}
