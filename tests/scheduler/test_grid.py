"""The scan grid: lists and ranges, serpentine order, the ping-pong walk at both ends."""

from __future__ import annotations

import pytest

from scheduler.grid import MAX_AXIS_POINTS, Grid, axis_values, expand_range


def walk(grid: Grid, steps: int, index: int = 0, direction: int = 1) -> list[int]:
    seq = [index]
    for _ in range(steps):
        index, direction = grid.advance(index, direction)
        seq.append(index)
    return seq


def test_grid_from_lists_is_pitch_outer_yaw_inner_serpentine():
    g = Grid([-10.0, 0.0, 10.0], [0.0, 20.0])
    assert [(p.yaw_deg, p.pitch_deg) for p in g.points] == [
        (-10.0, 0.0),
        (0.0, 0.0),
        (10.0, 0.0),
        (10.0, 20.0),
        (0.0, 20.0),
        (-10.0, 20.0),
    ]


def test_grid_from_ranges_includes_the_stop_value():
    g = Grid.from_spec({"start": -60, "stop": 60, "step": 30}, {"start": 0, "stop": 20, "step": 20})
    assert len(g) == 10
    assert [p.yaw_deg for p in g.points[:5]] == [-60.0, -30.0, 0.0, 30.0, 60.0]
    assert {p.pitch_deg for p in g.points} == {0.0, 20.0}


def test_range_with_fraction_steps_does_not_drift_and_may_stop_short():
    assert expand_range(0.0, 1.0, 0.1)[-1] == 1.0 and len(expand_range(0.0, 1.0, 0.1)) == 11
    assert expand_range(0.0, 1.0, 0.3) == [0.0, 0.3, 0.6, 0.9]
    assert expand_range(10.0, 0.0, -5.0) == [10.0, 5.0, 0.0]
    assert expand_range(5.0, 5.0, 1.0) == [5.0]


@pytest.mark.parametrize(
    "start,stop,step,msg",
    [
        (0, 10, 0, "must not be 0"),
        (0, 10, -1, "does not lead"),
        (0, 1, 1e-6, "points"),
        (0, float("nan"), 1, "finite"),
    ],
)
def test_bad_ranges_are_rejected_with_the_reason(start, stop, step, msg):
    with pytest.raises(ValueError, match=msg):
        expand_range(start, stop, step)


def test_bad_lists_are_rejected():
    with pytest.raises(ValueError, match="empty"):
        axis_values([])
    with pytest.raises(ValueError, match="finite"):
        axis_values([1.0, float("inf")])
    with pytest.raises(ValueError, match="points"):
        axis_values([0.0] * (MAX_AXIS_POINTS + 1))


def test_ping_pong_turns_at_both_ends_without_repeating_the_end_point():
    g = Grid([0.0, 1.0, 2.0, 3.0], [0.0])
    assert walk(g, 10) == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2]


def test_ping_pong_from_a_restored_position_and_direction():
    g = Grid([0.0, 1.0, 2.0], [0.0])
    assert walk(g, 4, index=2, direction=1) == [2, 1, 0, 1, 2]
    assert walk(g, 3, index=0, direction=-1) == [0, 1, 2, 1]


def test_one_and_two_point_grids():
    assert walk(Grid([5.0], [0.0]), 3) == [0, 0, 0, 0]
    assert walk(Grid([0.0, 1.0], [0.0]), 4) == [0, 1, 0, 1, 0]
