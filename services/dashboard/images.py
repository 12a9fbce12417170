"""Image files for the browser: containment inside the output directory, JPEG XL decoded to PNG or JPEG
(Chromium shows no JPEG XL) with a bounded LRU cache; only an image whose header agrees with its
CamEvent and stays under the pixel bound is decoded, a few at a time."""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import imagecodecs
import numpy as np

from encoder_worker.imaging import BAYER, debayer_superpixel, to_8bit

from .web_safety import JxlHeaderError, jxl_size

log = logging.getLogger("fgc.dashboard.images")

FORMATS = {"png": "image/png", "jpeg": "image/jpeg"}
DECODE_WAIT_S = 30.0


class DecodeBusy(RuntimeError):
    """Every decode slot stayed taken: the request is refused (503) rather than queued without end."""


def check_size(jxl: bytes, expected: tuple[object, object] | None, max_pixels: int) -> None:
    """Refuse (ValueError) a file whose header disagrees with its CamEvent's width x height, or is too large.

    A file in the output directory may be replaced, and a stored event may be forged: a decoder
    handed a 100k x 100k header would allocate tens of gigabytes before it notices anything.
    """
    try:
        w, h = jxl_size(jxl)
    except JxlHeaderError as exc:
        raise ValueError(str(exc)) from None
    if expected is not None and (w, h) != expected:
        raise ValueError(f"the file is {w}x{h}, its stored event says {expected[0]}x{expected[1]}")
    if w * h > max_pixels:
        raise ValueError(f"{w}x{h} exceeds the {max_pixels} pixels the dashboard decodes")


def contained(root: Path, path: str | Path, suffix: str) -> Path | None:
    """The real file `path` names if it lies inside root (symlinks resolved) and ends in suffix, else None.

    A stored event's path comes from the bus: whatever it says ("../../etc/passwd", a symlink out of
    the tree, another file type), nothing outside the output directory is ever read.
    """
    try:
        real = Path(path).resolve(strict=True)
        base = root.resolve(strict=True)
    except (OSError, RuntimeError, ValueError):
        return None
    if not real.name.endswith(suffix) or not real.is_relative_to(base) or not real.is_file():
        return None
    return real


def render(jxl: bytes, pixel_format: str | None, fmt: str) -> bytes:
    """Decode a .jxl and encode it as 8-bit PNG or JPEG (Mono16 by its high byte, a Bayer mosaic debayered
    at half size, as the thumbnails are)."""
    img = imagecodecs.jpegxl_decode(jxl)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if pixel_format in BAYER and img.ndim == 2:
        img = debayer_superpixel(to_8bit(img), pixel_format)
    img = np.ascontiguousarray(to_8bit(img))
    if fmt == "png":
        return bytes(imagecodecs.png_encode(img))
    return bytes(imagecodecs.jpeg8_encode(img, level=90))


class ImageCache:
    """Rendered images by a key (a file's path, mtime, size, format; or an S3 object's key and checksum);
    bounded by count and bytes, least recently used out."""

    def __init__(self, max_items: int, max_bytes: int, decode_slots: int = 2, max_pixels: int = 64_000_000):
        self.max_items = max_items
        self.max_bytes = max_bytes
        self.max_pixels = max_pixels
        self._slots = threading.BoundedSemaphore(decode_slots)
        self._items: OrderedDict[tuple, bytes] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(
        self, path: Path, pixel_format: str | None, fmt: str, expected: tuple[object, object] | None = None
    ) -> bytes:
        st = path.stat()
        key = (str(path), st.st_mtime_ns, st.st_size, fmt)
        return self.get_keyed(key, path.read_bytes, pixel_format, fmt, expected)

    def get_keyed(
        self,
        key: tuple,
        load: Callable[[], bytes],
        pixel_format: str | None,
        fmt: str,
        expected: tuple[object, object] | None = None,
    ) -> bytes:
        """The rendered image under `key` (it must change when the source does), loading and decoding
        the .jxl bytes from load() on a miss: a file here, an S3 object at the site dashboard."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                self.hits += 1
                return self._items[key]
            self.misses += 1
        jxl = load()
        check_size(jxl, expected, self.max_pixels)
        if not self._slots.acquire(timeout=DECODE_WAIT_S):
            raise DecodeBusy(f"every decode slot stayed busy for {DECODE_WAIT_S:g} s")
        try:
            out = render(jxl, pixel_format, fmt)
        finally:
            self._slots.release()
        with self._lock:
            if key not in self._items and len(out) <= self.max_bytes:
                self._items[key] = out
                self._bytes += len(out)
                while len(self._items) > self.max_items or self._bytes > self.max_bytes:
                    _, old = self._items.popitem(last=False)
                    self._bytes -= len(old)
        return out

    @property
    def size(self) -> tuple[int, int]:
        with self._lock:
            return len(self._items), self._bytes
