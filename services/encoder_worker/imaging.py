"""Pure pixel operations: 90° counter-clockwise rotation, the Bayer phase it implies, thumbnails."""

from __future__ import annotations

import numpy as np

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

BAYER = ("BayerRG8", "BayerGR8", "BayerGB8", "BayerBG8")


TILE = 256  # rows and columns of one block of the tiled rotation copy


def rotate_ccw(img: np.ndarray) -> np.ndarray:
    """Rotate 90° counter-clockwise (the original rig's orientation): the top-right corner becomes top-left.

    np.rot90(k=1) turns the first axis towards the second, which for row/column images is CCW. The result
    is a C-contiguous copy (the encoders want C order), made block by block: a plain copy of the rotated
    view walks the source by columns and misses the cache on every pixel; TILE x TILE blocks keep both
    sides in cache (about 40 % less time for a 5 MP Mono8 frame, measured in benchmarks/encoder_bench.py).
    An RGB8 pixel moves as one 3-byte item, half the time of moving three interleaved bytes.
    """
    if img.ndim == 3:
        h, w, c = img.shape
        items = np.ascontiguousarray(img).view(np.dtype((np.void, c * img.dtype.itemsize))).reshape(h, w)
        return np.ascontiguousarray(np.rot90(items, 1)).view(img.dtype).reshape(w, h, c)
    view = np.rot90(img, 1)
    rows, cols = view.shape
    if rows * cols <= TILE * TILE:
        return np.ascontiguousarray(view)
    out = np.empty((rows, cols), dtype=img.dtype)
    for i in range(0, rows, TILE):
        for j in range(0, cols, TILE):
            out[i : i + TILE, j : j + TILE] = view[i : i + TILE, j : j + TILE]
    return out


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


def _nearest(n: int, size: int) -> np.ndarray:
    """Indices of `size` nearest samples, one from the middle of each of `size` equal boxes of n."""
    return ((np.arange(size) + 0.5) * n / size).astype(np.intp)


def _thumb_size(h: int, w: int, longest: int) -> tuple[int, int]:
    scale = min(1.0, longest / max(h, w))
    return max(1, round(h * scale)), max(1, round(w * scale))


def thumbnail(img: np.ndarray, pixel_format: str, longest: int) -> np.ndarray:
    """An 8-bit image whose longest side is `longest` (never upscaled), box-sampled by nearest index.

    Decimated first, converted after: only the sampled pixels (for a Bayer mosaic, the sampled 2x2
    blocks) are read, converted to 8 bit and debayered, which gives the same pixels as converting the
    whole frame and sampling that, at a fraction of the cost for Mono16 and Bayer frames.
    """
    if pixel_format in BAYER:
        hh, hw = img.shape[0] // 2, img.shape[1] // 2
        if hh == 0 or hw == 0:
            return debayer_superpixel(img, pixel_format)
        th, tw = _thumb_size(hh, hw, longest)
        rows = 2 * _nearest(hh, th)[:, None] + np.array([0, 1])  # the two mosaic rows of each sampled block
        cols = 2 * _nearest(hw, tw)[:, None] + np.array([0, 1])
        blocks = img[rows.ravel()][:, cols.ravel()]  # same CFA phase: every block starts on an even index
        return np.ascontiguousarray(debayer_superpixel(blocks, pixel_format))
    h, w = img.shape[:2]
    th, tw = _thumb_size(h, w, longest)
    return np.ascontiguousarray(to_8bit(img[_nearest(h, th)][:, _nearest(w, tw)]))
