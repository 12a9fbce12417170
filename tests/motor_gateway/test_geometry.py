"""Counts <-> degrees: round trip, yaw wrap-around at 360 deg, soft limits, bad calibration."""

from __future__ import annotations

import math

import pytest

from motor_gateway.geometry import Axis, LimitError, normalize_180

YAW = Axis("yaw", 100.0, 0, -180.0, 180.0, wrap=True)
PITCH = Axis("pitch", 100.0, 0, -45.0, 90.0, wrap=False)


@pytest.mark.parametrize("deg", [-45.0, -12.34, 0.0, 0.01, 33.3, 90.0])
def test_round_trip_non_wrapping(deg):
    assert PITCH.degrees(PITCH.to_counts(deg)) == pytest.approx(deg, abs=0.005)


def test_zero_offset_and_reversed_axis():
    ax = Axis("pitch", -50.0, 1000, -10.0, 10.0)
    assert ax.to_counts(2.0) == 900
    assert ax.degrees(900) == pytest.approx(2.0)


def test_non_wrapping_limits_raise_with_reason():
    with pytest.raises(LimitError, match=r"pitch: target 90.5 deg outside limits \[-45, 90\]"):
        PITCH.to_counts(90.5)
    with pytest.raises(LimitError):
        PITCH.to_counts(-45.01)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e9, "10", None, True])
def test_nonsense_targets_raise(bad):
    with pytest.raises(LimitError):
        YAW.to_counts(bad)
    with pytest.raises(LimitError):
        PITCH.to_counts(bad)


@pytest.mark.parametrize(
    "heading,counts",
    [
        (0.0, 0),
        (359.0, -100),
        (360.0, 0),
        (370.0, 1000),
        (-190.0, 17000),
        (720.5, 50),
        (-0.5, -50),
        (90, 9000),
    ],
)
def test_wrap_takes_heading_modulo_360(heading, counts):
    assert YAW.to_counts(heading) == counts


def test_wrap_telemetry_is_normalised():
    assert YAW.degrees(-100) == pytest.approx(-1.0)
    assert YAW.degrees(18000) == pytest.approx(180.0)
    assert YAW.degrees(-18000) == pytest.approx(180.0)  # (-180, 180]
    assert YAW.degrees(36_100) == pytest.approx(1.0)  # beyond a full turn


def test_wrap_picks_the_equivalent_nearest_the_current_position():
    wide = Axis("yaw", 100.0, 0, -270.0, 270.0, wrap=True)
    assert wide.to_counts(200.0) == -16000  # from 0: -160 is nearer than 200
    assert wide.to_counts(200.0, current_counts=25000) == 20000  # from 250: 200 is nearer
    assert wide.to_counts(-90.0, current_counts=25000) == 27000  # 270 is the shortest move from 250
    assert YAW.to_counts(180.0, current_counts=-17000) == -18000  # the +-180 tie goes to the near side
    assert YAW.to_counts(180.0, current_counts=17000) == 18000


def test_wrap_with_narrow_limits_rejects_unreachable_headings():
    narrow = Axis("yaw", 100.0, 0, -30.0, 30.0, wrap=True)
    assert narrow.to_counts(350.0) == -1000
    with pytest.raises(LimitError, match="no equivalent inside limits"):
        narrow.to_counts(90.0)


def test_round_trip_wrap_over_many_headings():
    for i in range(-720, 721, 7):
        h = i + 0.25
        assert normalize_180(YAW.degrees(YAW.to_counts(h)) - h) == pytest.approx(0.0, abs=0.006)


def test_bad_calibration_is_refused():
    with pytest.raises(ValueError):
        Axis("yaw", 0.0)
    with pytest.raises(ValueError):
        Axis("yaw", 1.0, 0, 10.0, -10.0)
