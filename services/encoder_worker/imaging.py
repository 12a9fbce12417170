"""Pure pixel operations: 90° counter-clockwise rotation, the Bayer phase it implies, thumbnails."""

from __future__ import annotations

import numpy as np

BAYER = ("BayerRG8", "BayerGR8", "BayerGB8", "BayerBG8")


def rotate_ccw(img: np.ndarray) -> np.ndarray:
    """Rotate 90° counter-clockwise (the original rig's orientation): the top-right corner becomes top-left.

    np.rot90(k=1) turns the first axis towards the second, which for row/column images is CCW.
    A contiguous copy because the encoders want C order.
    """
    return np.ascontiguousarray(np.rot90(img, 1))


# the colours of the top-left 2x2 block of each mosaic, row by row
_TILES: dict[str, tuple[str, str]] = {
    "BayerRG8": ("RG", "GB"),
    "BayerGR8": ("GR", "BG"),
    "BayerGB8": ("GB", "RG"),
    "BayerBG8": ("BG", "GR"),
}


def _tile(pattern: str) -> tuple[str, str]:
    return _TILES[pattern]


def bayer_after_rot90_ccw(pattern: str, width: int) -> str:
    """The CFA name of a mosaic `width` pixels wide after rotate_ccw (its height does not matter).

    Rotated pixel (i, j) is source pixel (j, width-1-i), so the new phase depends on the parity of the
    source width: even turns RG->GB, GR->RG, GB->BG, BG->GR; odd keeps RG and BG and swaps GR<->GB.
    """
    if pattern not in BAYER:
        raise ValueError(f"not a Bayer pattern: {pattern!r}")
    tile = _tile(pattern)
    top = [tile[j % 2][(width - 1 - i) % 2] for i, j in ((0, 0), (0, 1))]
    return "Bayer" + "".join(top) + "8"


def to_8bit(img: np.ndarray) -> np.ndarray:
    """Mono16 -> 8 bit by its high byte (thumbnails only)."""
    if img.dtype == np.uint8:
        return img
    return (img >> 8).astype(np.uint8)


def debayer_superpixel(mosaic: np.ndarray, pattern: str) -> np.ndarray:
    """Half-resolution RGB from each 2x2 block (R, mean of the two G, B): good enough for a thumbnail."""
    h, w = (mosaic.shape[0] // 2) * 2, (mosaic.shape[1] // 2) * 2
    if h == 0 or w == 0:
        return np.zeros((1, 1, 3), dtype=np.uint8)
    m = mosaic[:h, :w].astype(np.uint16)
    tile = _tile(pattern)
    planes: dict[str, list[np.ndarray]] = {"R": [], "G": [], "B": []}
    for r in (0, 1):
        for c in (0, 1):
            planes[tile[r][c]].append(m[r::2, c::2])
    rgb = np.stack([planes["R"][0], (planes["G"][0] + planes["G"][1]) // 2, planes["B"][0]], axis=-1)
    return rgb.astype(np.uint8)


def thumbnail(img: np.ndarray, pixel_format: str, longest: int) -> np.ndarray:
    """An 8-bit image whose longest side is `longest` (never upscaled), box-sampled by nearest index."""
    if pixel_format in BAYER:
        img = debayer_superpixel(img, pixel_format)
    img = to_8bit(img)
    h, w = img.shape[:2]
    scale = min(1.0, longest / max(h, w))
    th, tw = max(1, round(h * scale)), max(1, round(w * scale))
    rows = ((np.arange(th) + 0.5) * h / th).astype(np.intp)
    cols = ((np.arange(tw) + 0.5) * w / tw).astype(np.intp)
    return np.ascontiguousarray(img[rows][:, cols])
