"""What every response carries and what no page may trust: the security headers (a strict CSP), JSON
made safe inside a <script> element, the only redirect targets a login may name, and the header of a
JPEG XL file (its size, read before anything is decoded)."""

from __future__ import annotations

import json
from typing import Any

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

# No inline script, no inline handler, no eval, nothing from another origin; the pages' only script is
# /static/app.js. Styles likewise (app.js sets element.style through the CSSOM, which CSP allows).
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
    "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
)
# FastAPI's /docs (Swagger UI) loads its bundle from a CDN; its start-up code is /static/swagger-init.js
DOCS_CSP = (
    "default-src 'self'; script-src 'self' https://cdn.jsdelivr.net; style-src 'self' https://cdn.jsdelivr.net; "
    "img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; "
    "form-action 'self'; frame-ancestors 'none'"
)
HEADERS: tuple[tuple[str, str], ...] = (
    ("x-frame-options", "DENY"),
    ("x-content-type-options", "nosniff"),
    ("referrer-policy", "no-referrer"),
    ("cross-origin-opener-policy", "same-origin"),
    ("permissions-policy", "camera=(), microphone=(), geolocation=()"),
)
HSTS = ("strict-transport-security", "max-age=31536000")

# inside <script type="application/json"> the HTML parser ends the element at "</script" and treats
# "<!--" specially; JSON allows these escapes, so the parsed value is the same
_SCRIPT_ESCAPES = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}
_SCRIPT_TABLE = str.maketrans(_SCRIPT_ESCAPES)


def script_json(obj: Any) -> str:
    """JSON for a <script> data block: no <, >, & or line/paragraph separator left as itself."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).translate(_SCRIPT_TABLE)


def security_headers(path: str, tls: bool) -> list[tuple[bytes, bytes]]:
    """The headers added to every response (path decides the CSP; HSTS only over TLS)."""
    csp = DOCS_CSP if path == "/docs" else CSP
    out = [("content-security-policy", csp), *HEADERS]
    if tls:
        out.append(HSTS)
    return [(k.encode(), v.encode()) for k, v in out]


def local_target(target: str | None) -> str:
    """Where a login may send the browser next: a path of this site, else "/".

    Browsers treat a backslash as a slash and drop tabs and newlines, so "/\\evil.com" and "/\\t/evil"
    are other hosts just as "//evil.com" and "https://evil.com" are.
    """
    if not target or not target.startswith("/"):
        return "/"
    if "\\" in target or any(ord(c) < 0x20 or ord(c) == 0x7F for c in target):
        return "/"
    if target.startswith("//"):
        return "/"
    return target


class JxlHeaderError(ValueError):
    """Not a JPEG XL file whose size can be read."""


class _Bits:
    def __init__(self, data: bytes):
        self.data = data
        self.pos = 0  # in bits, least significant first (JPEG XL's order)

    def u(self, n: int) -> int:
        value = 0
        for i in range(n):
            byte = self.pos >> 3
            if byte >= len(self.data):
                raise JxlHeaderError("JPEG XL header truncated")
            value |= ((self.data[byte] >> (self.pos & 7)) & 1) << i
            self.pos += 1
        return value

    def u32(self, *dist: tuple[int, int]) -> int:
        offset, bits = dist[self.u(2)]
        return offset + self.u(bits)


_RATIOS = {1: (1, 1), 2: (12, 10), 3: (4, 3), 4: (3, 2), 5: (16, 9), 6: (5, 4), 7: (2, 1)}
_SIG_CONTAINER = b"\x00\x00\x00\x0cJXL \r\n\x87\n"


def _codestream(data: bytes) -> bytes:
    """The start of the codestream: the file itself, or the first jxlc/jxlp box of an ISOBMFF container."""
    if data[:2] == b"\xff\x0a":
        return data
    if not data.startswith(_SIG_CONTAINER):
        raise JxlHeaderError("not a JPEG XL file")
    pos = 0
    while pos + 8 <= len(data):
        size = int.from_bytes(data[pos : pos + 4], "big")
        kind = data[pos + 4 : pos + 8]
        head = 8
        if size == 1:
            size, head = int.from_bytes(data[pos + 8 : pos + 16], "big"), 16
        end = len(data) if size == 0 else pos + size
        if kind == b"jxlc":
            return data[pos + head : end]
        if kind == b"jxlp":
            return data[pos + head + 4 : end]  # after the part's 4-byte index
        if size < head and size != 0:
            break
        pos = end
    raise JxlHeaderError("JPEG XL container without a codestream box")


def jxl_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a JPEG XL file's SizeHeader, without decoding any pixel."""
    cs = _codestream(data)
    if cs[:2] != b"\xff\x0a":
        raise JxlHeaderError("JPEG XL codestream signature missing")
    b = _Bits(cs[2:])
    if b.u(1):  # small: multiples of 8 up to 256
        height = (b.u(5) + 1) * 8
        ratio = b.u(3)
        width = (b.u(5) + 1) * 8 if ratio == 0 else 0
    else:
        height = b.u32((1, 9), (1, 13), (1, 18), (1, 30))
        ratio = b.u(3)
        width = b.u32((1, 9), (1, 13), (1, 18), (1, 30)) if ratio == 0 else 0
    if ratio:
        num, den = _RATIOS[ratio]
        width = height * num // den
    return width, height
