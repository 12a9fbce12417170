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
