"""Image files for the browser: containment inside the output directory, JPEG XL decoded to PNG or JPEG
(Chromium shows no JPEG XL) with a bounded LRU cache."""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import imagecodecs
import numpy as np

from encoder_worker.imaging import BAYER, debayer_superpixel, to_8bit

log = logging.getLogger("fgc.dashboard.images")

FORMATS = {"png": "image/png", "jpeg": "image/jpeg"}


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

    def __init__(self, max_items: int, max_bytes: int):
        self.max_items = max_items
        self.max_bytes = max_bytes
        self._items: OrderedDict[tuple, bytes] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, path: Path, pixel_format: str | None, fmt: str) -> bytes:
        st = path.stat()
        return self.get_keyed((str(path), st.st_mtime_ns, st.st_size, fmt), path.read_bytes, pixel_format, fmt)

    def get_keyed(self, key: tuple, load: Callable[[], bytes], pixel_format: str | None, fmt: str) -> bytes:
        """The rendered image under `key` (it must change when the source does), loading and decoding
        the .jxl bytes from load() on a miss: a file here, an S3 object at the site dashboard."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                self.hits += 1
                return self._items[key]
            self.misses += 1
        out = render(load(), pixel_format, fmt)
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
