"""The spool reader/validator: a round trip through the writer, and every kind of broken file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from encoder_worker import spool
from encoder_worker.files import Claim

from .helpers import asymmetric


@pytest.mark.parametrize(
    "fmt,dtype,channels",
    [("Mono8", np.uint8, 0), ("Mono16", np.uint16, 0), ("RGB8", np.uint8, 3), ("BayerGR8", np.uint8, 0)],
)
def test_round_trip(tmp_path, fmt, dtype, channels):
    img = asymmetric(5, 7, dtype, channels)
    header = spool.make_header("cap-1", "cam0", img, fmt, yaw_deg=12.5, pitch_deg=-3.0, frame_id=9)
    path = spool.write(tmp_path, header, spool.pixel_bytes(img, fmt))
    assert path.name == "cap-1.cam0.frame"
    assert not list(tmp_path.glob(".*.tmp"))
    frame = spool.parse(path.read_bytes(), path.name)
    assert frame.header == header
    assert np.array_equal(frame.array(), img)
    assert frame.array().dtype == dtype


def test_mono16_is_little_endian_on_disk(tmp_path):
    img = np.array([[0x0102, 0xA0B0]], dtype=np.uint16)
    raw = spool.pixel_bytes(img, "Mono16")
    assert raw == b"\x02\x01\xb0\xa0"


def test_names():
    assert spool.parse_name("c-1.cam0.frame") == ("c-1", "cam0")
    for bad in (".c-1.cam0.frame.tmp", "c-1.cam0.frame.tmp", "c-1.frame", "a.b.c.frame", "x", "../a.cam0.frame"):
        assert spool.parse_name(bad) is None, bad


def _good() -> tuple[dict, bytes]:
    img = asymmetric(4, 6)
    return spool.make_header("cap-1", "cam0", img, "Mono8"), spool.pixel_bytes(img, "Mono8")


def _with(**changes) -> bytes:
    header, pixels = _good()
    header.update(changes)
    return spool.serialize(header, pixels)


BROKEN = {
    "empty": (b"", "spool.truncated"),
    "short prefix": (b"FGCSPL01\x10", "spool.truncated"),
    "bad magic": (b"FGCSPL03" + spool.serialize(*_good())[8:], "spool.bad_magic"),
    "version 2 without orientation": (b"FGCSPL02" + spool.serialize(*_good())[8:], "spool.bad_header"),
    "version 2, unknown orientation": (_with(orientation="rot90cw"), "spool.bad_header"),
    "version 1 with an orientation": (b"FGCSPL01" + _with(orientation="rot90ccw")[8:], "spool.bad_header"),
    "header cut": (spool.serialize(*_good())[:30], "spool.truncated"),
    "pixels cut": (spool.serialize(*_good())[:-1], "spool.truncated"),
    "pixels extra": (spool.serialize(*_good()) + b"\0", "spool.bad_payload"),
    "huge header length": (b"FGCSPL01" + (2**31).to_bytes(4, "little") + b"{}", "spool.bad_header"),
    "not json": (b"FGCSPL01" + (3).to_bytes(4, "little") + b"{x}", "spool.bad_header"),
    "not utf-8": (b"FGCSPL01" + (2).to_bytes(4, "little") + b"\xff\xfe", "spool.bad_header"),
    "json array": (b"FGCSPL01" + (2).to_bytes(4, "little") + b"[]", "spool.bad_header"),
    "NaN yaw": (b"FGCSPL01" + (11).to_bytes(4, "little") + b'{"yaw":NaN}', "spool.bad_header"),
    "path-like label": (_with(label="../etc"), "spool.bad_header"),
    "path-like capture id": (_with(capture_id="a/b"), "spool.bad_header"),
    "unknown format": (_with(pixel_format="Mono12"), "spool.bad_header"),
    "width mismatch": (_with(width=5), "spool.bad_header"),
    "zero width": (_with(width=0, payload_bytes=0), "spool.bad_header"),
    "bool width": (_with(width=True), "spool.bad_header"),
    "string yaw": (_with(yaw_deg="12"), "spool.bad_header"),
    "negative unix_ms": (_with(unix_ms=-1), "spool.bad_header"),
    "missing frame_id": (
        spool.serialize({k: v for k, v in _good()[0].items() if k != "frame_id"}, _good()[1]),
        "spool.bad_header",
    ),
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_broken_files_are_rejected_with_a_code(name):
    data, code = BROKEN[name]
    with pytest.raises(spool.SpoolError) as exc:
        spool.parse(data)
    assert exc.value.code == code, str(exc.value)


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_broken_files_are_rejected_with_a_code_also_through_the_mapping(tmp_path, name):
    data, code = BROKEN[name]
    f = tmp_path / "cap-1.cam0.frame"
    f.write_bytes(data)
    claim = Claim.take(f)
    try:
        with pytest.raises(spool.SpoolError) as exc, claim.mapped() as view:
            spool.parse(view)
    finally:
        claim.release()
    assert exc.value.code == code, str(exc.value)


def test_file_name_must_match_the_header():
    data = spool.serialize(*_good())
    spool.parse(data, "cap-1.cam0.frame")
    with pytest.raises(spool.SpoolError, match="holds capture"):
        spool.parse(data, "cap-2.cam0.frame")


def test_unknown_header_fields_are_ignored():
    header, pixels = _good()
    header["future_field"] = {"x": 1}
    frame = spool.parse(spool.serialize(header, pixels))
    assert frame.header["future_field"] == {"x": 1}
    json.dumps(frame.header)


def test_the_pixels_are_a_view_of_the_given_bytes_not_a_copy():
    header, pixels = _good()
    buf = bytearray(spool.serialize(header, pixels))
    frame = spool.parse(buf)
    assert isinstance(frame.pixels, memoryview) and frame.pixels == pixels
    buf[-1] ^= 0xFF  # the frame sees the buffer it was parsed from
    assert frame.pixels[-1] == pixels[-1] ^ 0xFF
    assert frame.header_only().header == frame.header and len(frame.header_only().pixels) == 0
