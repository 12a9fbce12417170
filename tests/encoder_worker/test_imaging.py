"""Pure pixel operations: rotation direction, the Bayer phase after rotation, thumbnails."""

from __future__ import annotations

import numpy as np
import pytest

from encoder_worker.imaging import BAYER, bayer_after_rot90_ccw, debayer_superpixel, rotate_ccw, thumbnail


def test_rotation_is_counter_clockwise():
    # 2 rows x 3 columns, every value distinct
    img = np.array([[1, 2, 3], [4, 5, 6]], dtype=np.uint8)
    rot = rotate_ccw(img)
    # CCW: the right column becomes the top row, read top to bottom -> left to right
    assert rot.tolist() == [[3, 6], [2, 5], [1, 4]]
    assert rot.flags.c_contiguous


def test_rotation_keeps_rgb_channels_together():
    img = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    rot = rotate_ccw(img)
    assert rot.shape == (3, 2, 3)
    assert rot[0, 0].tolist() == img[0, 2].tolist()  # top-right pixel -> top-left
    assert rot[2, 1].tolist() == img[1, 0].tolist()  # bottom-left pixel -> bottom-right


def _colour_map(pattern: str, h: int, w: int) -> np.ndarray:
    tiles = {"BayerRG8": "RGGB", "BayerGR8": "GRBG", "BayerGB8": "GBRG", "BayerBG8": "BGGR"}[pattern]
    tile = np.array(list(tiles)).reshape(2, 2)
    return np.tile(tile, (h // 2 + 1, w // 2 + 1))[:h, :w]


@pytest.mark.parametrize("pattern", BAYER)
@pytest.mark.parametrize("w", [6, 7])
def test_bayer_name_after_rotation_matches_the_rotated_colour_map(pattern, w):
    # rotate a map of which colour each photosite sees, and read the new top-left 2x2 block off it
    h = 4
    rotated = rotate_ccw(_colour_map(pattern, h, w))
    expected = "Bayer" + rotated[0, 0] + rotated[0, 1] + "8"
    got = bayer_after_rot90_ccw(pattern, w)
    assert got == expected
    # and the claimed pattern describes the whole rotated mosaic, not just its corner
    assert (_colour_map(got, *rotated.shape) == rotated).all()


def test_known_phases_for_even_and_odd_widths():
    assert bayer_after_rot90_ccw("BayerRG8", 640) == "BayerGB8"
    assert bayer_after_rot90_ccw("BayerRG8", 641) == "BayerRG8"
    assert bayer_after_rot90_ccw("BayerGR8", 641) == "BayerGB8"
    with pytest.raises(ValueError):
        bayer_after_rot90_ccw("Mono8", 640)


def test_superpixel_debayer_picks_the_right_colours():
    # an RGGB mosaic of a pure red scene: R sites 200, G 0, B 0
    m = np.zeros((4, 4), np.uint8)
    m[0::2, 0::2] = 200
    rgb = debayer_superpixel(m, "BayerRG8")
    assert rgb.shape == (2, 2, 3)
    assert (rgb[..., 0] == 200).all() and (rgb[..., 1:] == 0).all()
    # read as BGGR the same mosaic is a blue scene
    assert (debayer_superpixel(m, "BayerBG8")[..., 2] == 200).all()


def test_thumbnail_longest_side_and_8_bit():
    img = np.arange(300 * 120, dtype=np.uint16).reshape(300, 120) * 7
    t = thumbnail(img, "Mono16", 100)
    assert t.dtype == np.uint8 and t.shape == (100, 40)
    assert t[0, 0] == img[1, 1] >> 8  # nearest sample from the first 3x3 box
    small = np.zeros((10, 20), np.uint8)
    assert thumbnail(small, "Mono8", 256).shape == (10, 20)  # never upscaled
    assert thumbnail(np.zeros((64, 48), np.uint8), "BayerRG8", 16).shape == (16, 12, 3)


# ---- the faster rotation and thumbnail store exactly what the plain definitions give ------------------
def _reference_thumbnail(img: np.ndarray, pixel_format: str, longest: int) -> np.ndarray:
    """The definition the thumbnail keeps: convert (or debayer) the whole frame, then nearest-sample it."""
    if pixel_format in BAYER:
        img = debayer_superpixel(img, pixel_format)
    if img.dtype != np.uint8:
        img = (img >> 8).astype(np.uint8)
    h, w = img.shape[:2]
    scale = min(1.0, longest / max(h, w))
    th, tw = max(1, round(h * scale)), max(1, round(w * scale))
    rows = ((np.arange(th) + 0.5) * h / th).astype(np.intp)
    cols = ((np.arange(tw) + 0.5) * w / tw).astype(np.intp)
    return img[rows][:, cols]


def _random(shape: tuple[int, ...], dtype, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, np.iinfo(dtype).max, shape, dtype=dtype, endpoint=True)


@pytest.mark.parametrize(
    "shape,dtype",
    [
        ((2048, 2448), np.uint8),  # the rig's frame: tiles that do not divide either side
        ((513, 257), np.uint8),
        ((256, 256), np.uint8),  # exactly one tile
        ((1, 1000), np.uint8),
        ((1000, 1), np.uint16),
        ((777, 1031), np.uint16),
        ((300, 517, 3), np.uint8),
        ((2048, 2448, 3), np.uint8),
    ],
)
def test_tiled_rotation_equals_numpy_rot90(shape, dtype):
    img = _random(shape, dtype, seed=sum(shape))
    rot = rotate_ccw(img)
    assert np.array_equal(rot, np.rot90(img, 1))
    assert rot.dtype == img.dtype and rot.flags.c_contiguous and rot.flags.writeable


def test_rotation_of_a_read_only_spool_buffer():
    buf = _random((600, 700, 3), np.uint8, seed=3).tobytes()
    img = np.frombuffer(buf, np.uint8).reshape(600, 700, 3)  # as SpoolFrame.array() gives it
    assert np.array_equal(rotate_ccw(img), np.rot90(img, 1))


@pytest.mark.parametrize(
    "fmt,shape,dtype",
    [
        ("Mono8", (2448, 2048), np.uint8),
        ("Mono16", (2448, 2048), np.uint16),
        ("RGB8", (2448, 2048, 3), np.uint8),
        ("Mono8", (37, 50), np.uint8),
        ("Mono16", (5, 3000), np.uint16),
        ("RGB8", (100, 3), np.uint8),
        *((p, (2448, 2048), np.uint8) for p in BAYER),
        ("BayerRG8", (51, 37), np.uint8),  # odd sides: the last row/column is no whole block
        ("BayerGB8", (2, 9), np.uint8),
        ("BayerBG8", (1, 9), np.uint8),  # not one whole block
    ],
)
@pytest.mark.parametrize("longest", [16, 100, 256, 5000])
def test_decimated_thumbnail_equals_the_full_frame_definition(fmt, shape, dtype, longest):
    img = _random(shape, dtype, seed=len(fmt) + longest)
    got = thumbnail(img, fmt, longest)
    want = _reference_thumbnail(img, fmt, longest)
    assert got.dtype == np.uint8 and got.flags.c_contiguous
    assert got.shape == want.shape and np.array_equal(got, want)
