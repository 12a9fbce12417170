"""What the Aravis fake camera puts into a frame, as a function of frame id and pixel position.

The fake camera (aravis src/arvfakecamera.c, arv_fake_camera_diagonal_ramp) fills pixel (x, y) of frame f
from k = x + y + f with a gain/exposure scale (exactly 1.0 at GainRaw 0 and 10000 us exposure):
  Mono8   k mod 255
  Mono16  (256 k) mod 65535, little endian
  Bayer*8 / RGB8  a jet colour map indexed by (k mod 255), by Bayer site parity for the mosaics.
The colour map is not re-typed here: `learn_table` reads it from a frame captured by an independent
client (system python3 + gi Aravis, tests/camera_service/gi_reference.py) on a separate fake camera,
and the Mono formulas are checked against such a capture too. So a spool frame passes only if its
pixels equal what Aravis delivers to another client for the same frame id and settings.
"""

from __future__ import annotations

import numpy as np

BPP = {"Mono8": 1, "Mono16": 2, "BayerGR8": 1, "BayerRG8": 1, "BayerGB8": 1, "BayerBG8": 1, "RGB8": 3}
REFERENCE_EXPOSURE_US = 10000.0  # scale 1 + 0 + log10(10000 / 10000) = 1.0


def as_array(raw: bytes, fmt: str, width: int, height: int) -> np.ndarray:
    """(h, w, bpp) uint8 view of a frame's bytes."""
    return np.frombuffer(raw, dtype=np.uint8, count=width * height * BPP[fmt]).reshape(height, width, BPP[fmt])


def mono_formula(fmt: str, frame_id: int, width: int, height: int) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width].astype(np.int64)
    k = x + y + int(frame_id)
    if fmt == "Mono8":
        return (k % 255).astype(np.uint8).reshape(height, width, 1)
    if fmt == "Mono16":
        return ((256 * k) % 65535).astype("<u2").view(np.uint8).reshape(height, width, 2)
    raise ValueError(fmt)


def learn_table(raw: bytes, fmt: str, width: int, height: int, frame_id: int) -> np.ndarray:
    """(255, 2, 2, bpp) table: value by (k mod 255, x parity, y parity), from a reference capture."""
    img = as_array(raw, fmt, width, height)
    table = np.zeros((255, 2, 2, BPP[fmt]), dtype=np.uint8)
    seen = np.zeros((255, 2, 2), dtype=bool)
    for y in range(height):
        for x in range(width):
            idx = (x + y + frame_id) % 255
            key = (idx, x & 1, y & 1)
            if seen[key] and not np.array_equal(table[key], img[y, x]):
                raise AssertionError(f"{fmt}: reference frame is not a function of (k mod 255, parity) at {x},{y}")
            table[key] = img[y, x]
            seen[key] = True
    if not seen.all():
        raise AssertionError(f"{fmt}: reference frame too small to cover every (index, parity)")
    return table


def expected(fmt: str, frame_id: int, width: int, height: int, table: np.ndarray | None) -> np.ndarray:
    if fmt in ("Mono8", "Mono16"):
        return mono_formula(fmt, frame_id, width, height)
    y, x = np.mgrid[0:height, 0:width]
    return table[(x + y + int(frame_id)) % 255, x & 1, y & 1]
