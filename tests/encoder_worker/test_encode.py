"""The pure encode path: settings -> libjxl parameters, and what encode_frame returns, decoded by djxl."""

from __future__ import annotations

import hashlib
import itertools
import threading
from concurrent.futures import ThreadPoolExecutor

import imagecodecs
import numpy as np
import pytest

from encoder_worker import spool
from encoder_worker.encode import EncodeError, EncoderSettings, encode_frame, encode_hashing, stored_event
from fgc_common.schemas import store

from .helpers import asymmetric, djxl_decode, needs_djxl


def test_settings_mapping():
    s = EncoderSettings(lossless=True, effort=7, distance=2.0, threads=4)
    assert s.jxl_params("Mono8") == {"effort": 7, "bitspersample": 8, "numthreads": 4, "lossless": True}
    assert s.jxl_params("Mono16")["bitspersample"] == 16
    lossy = EncoderSettings(lossless=False, effort=1, distance=2.5, threads=0)
    assert lossy.jxl_params("RGB8") == {
        "effort": 1,
        "bitspersample": 8,
        "numthreads": None,
        "lossless": False,
        "distance": 2.5,
    }
    # a Bayer mosaic is never encoded lossy, whatever the config says
    assert lossy.jxl_params("BayerRG8")["lossless"] is True and "distance" not in lossy.jxl_params("BayerRG8")


def test_settings_from_config_table():
    from encoder_worker.config import EncoderWorkerSettings

    cfg = EncoderWorkerSettings(lossless=False, effort=9, distance=0.5, threads=1, thumbnail_px=0)
    s = EncoderSettings.from_config(cfg)
    assert (s.lossless, s.effort, s.distance, s.threads, s.thumbnail_px) == (False, 9, 0.5, 1, 0)
    with pytest.raises(ValueError):
        EncoderWorkerSettings(effort=11)
    with pytest.raises(ValueError):
        EncoderWorkerSettings(instance="a/b")
    with pytest.raises(ValueError):
        EncoderWorkerSettings(lossles=True)  # a typo is an error, not ignored


def _frame(img, fmt, **fields) -> spool.SpoolFrame:
    header = spool.make_header(
        "cap-7", "cam1", img, fmt, yaw_deg=33.25, pitch_deg=-4.5, frame_id=17, unix_ms=1_797_130_000_123, **fields
    )
    return spool.parse(spool.serialize(header, spool.pixel_bytes(img, fmt)))


@needs_djxl
@pytest.mark.parametrize(
    "fmt,dtype,channels,effort",
    [
        ("Mono8", np.uint8, 0, 1),
        ("Mono8", np.uint8, 0, 3),
        ("Mono16", np.uint16, 0, 1),
        ("Mono16", np.uint16, 0, 7),
        ("RGB8", np.uint8, 3, 3),
        ("BayerBG8", np.uint8, 0, 1),
    ],
)
def test_lossless_decodes_with_djxl_to_the_rotated_frame(tmp_path, fmt, dtype, channels, effort):
    img = asymmetric(37, 50, dtype, channels)
    enc = encode_frame(_frame(img, fmt), EncoderSettings(lossless=True, effort=effort, thumbnail_px=16))
    (tmp_path / "x.jxl").write_bytes(enc.jxl)
    out = djxl_decode(tmp_path / "x.jxl", tmp_path)
    assert out.dtype == dtype
    assert np.array_equal(out, np.rot90(img, 1))
    assert (enc.width, enc.height) == (37, 50)
    assert enc.lossless and enc.distance is None and enc.effort == effort
    thumb = imagecodecs.jpeg8_decode(enc.thumbnail)
    assert max(thumb.shape[:2]) == 16 and thumb.dtype == np.uint8


@needs_djxl
@pytest.mark.parametrize("fmt,channels", [("Mono8", 0), ("RGB8", 3)])
def test_lossy_is_close_and_smaller(tmp_path, fmt, channels):
    # a smooth image: lossy coding of noise would say nothing about the tolerance
    y, x = np.mgrid[0:96, 0:128]
    img = ((np.sin(x / 9.0) + np.cos(y / 7.0)) * 60 + 128).astype(np.uint8)
    if channels:
        img = np.stack([img, img[::-1], 255 - img], axis=-1)
    lossless = encode_frame(_frame(img, fmt), EncoderSettings(lossless=True, effort=3))
    enc = encode_frame(_frame(img, fmt), EncoderSettings(lossless=False, effort=3, distance=1.0))
    assert not enc.lossless and enc.distance == 1.0
    assert len(enc.jxl) < len(lossless.jxl)
    (tmp_path / "x.jxl").write_bytes(enc.jxl)
    out = djxl_decode(tmp_path / "x.jxl", tmp_path).astype(int)
    err = out - np.rot90(img, 1).astype(int)
    psnr = 10 * np.log10(255.0**2 / np.mean(err.astype(float) ** 2))
    assert psnr > 35.0, f"PSNR {psnr:.1f} dB at distance 1"


def test_bayer_is_stored_lossless_with_the_rotated_pattern():
    img = asymmetric(8, 10)
    enc = encode_frame(_frame(img, "BayerRG8"), EncoderSettings(lossless=False, distance=3.0))
    assert enc.lossless and enc.pixel_format == "BayerGB8" and enc.source_pixel_format == "BayerRG8"
    assert np.array_equal(imagecodecs.jpegxl_decode(enc.jxl), np.rot90(img, 1))


def test_encode_ms_comes_from_the_injected_clock_and_the_event_validates():
    ticks = itertools.count(start=10.0, step=0.25)
    frame = _frame(asymmetric(6, 4), "Mono8", serial="S1")
    enc = encode_frame(frame, EncoderSettings(thumbnail_px=0), clock=lambda: next(ticks))
    assert enc.encode_ms == 250.0 and enc.thumbnail is None
    data = stored_event(frame, enc, "/data/cam1/1797130000123.jxl", None)
    store().validate_data("fgc.image.stored.v1", data)
    assert data["yaw_deg"] == 33.25 and data["pitch_deg"] == -4.5 and data["frame_id"] == 17
    assert (data["width"], data["height"], data["bytes"]) == (6, 4, len(enc.jxl))
    assert data["thumbnail_path"] is None and "distance" not in data


@pytest.mark.parametrize(
    "fmt,dtype,channels",
    [("Mono8", np.uint8, 0), ("Mono16", np.uint16, 0), ("RGB8", np.uint8, 3), ("BayerGR8", np.uint8, 0)],
)
def test_a_full_size_frame_decodes_pixel_exact_to_the_rotated_frame(fmt, dtype, channels):
    # the rig's 2448 x 2048 frame (several rotation tiles, none dividing a side): what is stored is the frame
    # turned 90 deg CCW, pixel for pixel, and the thumbnail is the JPEG of the plain full-frame definition
    from .test_imaging import _reference_thumbnail

    shape = (2048, 2448, channels) if channels else (2048, 2448)
    img = np.random.default_rng(7).integers(0, np.iinfo(dtype).max, shape, dtype=dtype, endpoint=True)
    settings = EncoderSettings(lossless=True, effort=1, thumbnail_px=256)
    frame = _frame(img, fmt)
    enc = encode_frame(frame, settings)
    assert np.array_equal(imagecodecs.jpegxl_decode(enc.jxl), np.rot90(img, 1))
    assert (enc.width, enc.height) == (2048, 2448)
    reference = _reference_thumbnail(np.rot90(img, 1), enc.pixel_format, 256)
    assert enc.thumbnail == bytes(imagecodecs.jpeg8_encode(np.ascontiguousarray(reference), level=80))


def test_the_encode_start_comes_from_the_injected_wall_clock_and_is_announced():
    frame = _frame(asymmetric(6, 4), "Mono8")
    enc = encode_frame(frame, EncoderSettings(thumbnail_px=0), wall_ms=lambda: 1_797_130_000_500)
    assert enc.started_unix_ms == 1_797_130_000_500
    data = stored_event(frame, enc, "/data/cam1/1797130000123.jxl", None)
    store().validate_data("fgc.image.stored.v1", data)
    assert data["encode_started_unix_ms"] == 1_797_130_000_500


def test_encode_hashing_gives_the_same_file_and_the_hash_of_the_source_pixels():
    img = asymmetric(40, 56, seed=4)
    frame = spool.parse(spool.serialize(spool.make_header("c", "cam0", img, "Mono8"), spool.pixel_bytes(img, "Mono8")))
    settings = EncoderSettings(effort=1, thumbnail_px=16)
    with ThreadPoolExecutor(1) as hasher:
        enc, digest = encode_hashing(frame, settings, hasher)
    assert digest == hashlib.sha256(spool.pixel_bytes(img, "Mono8")).hexdigest()
    alone = encode_frame(frame, settings)
    assert enc.jxl == alone.jxl
    assert enc.thumbnail == alone.thumbnail and enc.thumbnail is not None  # made on the hasher meanwhile


def test_a_thumbnail_refused_on_the_side_thread_is_an_encode_error(monkeypatch):
    img = asymmetric(8, 6)
    frame = spool.parse(spool.serialize(spool.make_header("c", "cam0", img, "Mono8"), spool.pixel_bytes(img, "Mono8")))

    def refuse(*args, **kwargs):
        raise RuntimeError("jpeg refused")

    monkeypatch.setattr(imagecodecs, "jpeg8_encode", refuse)
    with ThreadPoolExecutor(1) as hasher, pytest.raises(EncodeError, match="thumbnail"):
        encode_hashing(frame, EncoderSettings(effort=1, thumbnail_px=4), hasher)


def test_encode_hashing_waits_for_the_hash_also_when_the_encode_fails(monkeypatch):
    img = asymmetric(4, 6)
    frame = spool.parse(spool.serialize(spool.make_header("c", "cam0", img, "Mono8"), spool.pixel_bytes(img, "Mono8")))
    release = threading.Event()

    class Held(ThreadPoolExecutor):  # the hash does not end until the test says so
        def submit(self, fn, *args, **kwargs):
            def held(*a):
                release.wait(10)
                return fn(*a)

            return super().submit(held, *args, **kwargs)

    def refuse(*args, **kwargs):
        raise RuntimeError("libjxl refused")

    monkeypatch.setattr(imagecodecs, "jpegxl_encode", refuse)
    outcome: list[BaseException] = []

    def run() -> None:
        try:
            encode_hashing(frame, EncoderSettings(effort=1), hasher)
        except BaseException as exc:
            outcome.append(exc)

    with Held(1) as hasher:
        runner = threading.Thread(target=run)
        runner.start()
        runner.join(0.3)
        assert runner.is_alive() and not outcome, "the encode error came out while the hash still read the pixels"
        release.set()
        runner.join(10)
    assert len(outcome) == 1 and isinstance(outcome[0], EncodeError)


@needs_djxl
@pytest.mark.parametrize(
    "fmt,dtype,channels",
    [("Mono8", np.uint8, 0), ("Mono16", np.uint16, 0), ("RGB8", np.uint8, 3), ("BayerGR8", np.uint8, 0)],
)
def test_a_frame_spooled_rotated_is_stored_exactly_as_one_rotated_here(tmp_path, fmt, dtype, channels):
    # spool version 2 (the camera-service rotates while it copies): the pixels, read through a read-only
    # mapping as the worker does, are encoded as they are; the stored file, its facts and its thumbnail
    # are the same bytes as for the version-1 file of the same frame, and djxl shows the frame turned CCW
    import mmap

    img = asymmetric(37, 50, dtype, channels)
    fields = dict(yaw_deg=33.25, pitch_deg=-4.5, frame_id=17, unix_ms=1_797_130_000_123)
    header, payload = spool.rotated_file("cap-7", "cam1", img, fmt, **fields)
    path = tmp_path / spool.file_name("cap-7", "cam1")
    path.write_bytes(spool.serialize(header, payload))
    assert path.read_bytes()[:8] == b"FGCSPL02"
    settings = EncoderSettings(lossless=True, effort=1, thumbnail_px=16)
    with (
        open(path, "rb") as f,
        mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mapped,
        memoryview(mapped) as view,
    ):
        frame = spool.parse(view, path.name)
        assert frame.rotated and frame.array().shape[:2] == (50, 37)  # width rows of height pixels
        enc = encode_frame(frame, settings)
        del frame
    plain = encode_frame(_frame(img, fmt), settings)
    assert enc.jxl == plain.jxl and enc.thumbnail == plain.thumbnail
    assert (enc.width, enc.height, enc.pixel_format) == (plain.width, plain.height, plain.pixel_format)
    (tmp_path / "x.jxl").write_bytes(enc.jxl)
    assert np.array_equal(djxl_decode(tmp_path / "x.jxl", tmp_path), np.rot90(img, 1))
