"""The small geometry helpers against their definitions."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from model.field import block, clamp_to_walls
from model.geometry import facing, keep_distance
from model.params import FieldConfig


def test_facing_points_from_one_point_to_the_other_and_is_zero_for_one_point() -> None:
    assert facing((1.0, 2.0), (4.0, 6.0)) == math.atan2(4.0, 3.0)
    assert facing((-1.0, -2.0), (-3.0, -2.0)) == math.pi
    assert facing((1.5, -0.5), (1.5, -0.5)) == 0.0


def test_block_stops_a_step_at_the_robot_radius_it_is_given_or_else_the_fields() -> None:
    from model.field import block

    field = FieldConfig()
    robot = (2.0, 0.0)
    for radius, stop in ((None, field.stop_robot), (0.8, 0.8)):
        x, y = block((1.0, 0.0), (1.5, 0.0), field, robot, radius)
        assert math.hypot(x - robot[0], y - robot[1]) == pytest.approx(stop)


def test_keep_distance_pulls_a_step_back_along_the_line_from_the_other_wherever_it_stands() -> None:
    from model.geometry import keep_distance

    other = (2.0, 1.0)
    before = (2.0 - 1.0, 1.0 - 0.2)  # 1.02 m from it
    after = (2.0 - 0.3, 1.0 - 0.1)  # a step to 0.32 m
    x, y = keep_distance(before, after, other, 0.6)
    assert math.hypot(x - other[0], y - other[1]) == pytest.approx(0.6)
    assert math.atan2(y - other[1], x - other[0]) == pytest.approx(math.atan2(after[1] - other[1], after[0] - other[0]))
    # Already closer than d_min: it may not close in further than it was.
    x, y = keep_distance((1.6, 1.0), (1.7, 1.0), other, 0.6)
    assert math.hypot(x - other[0], y - other[1]) == pytest.approx(0.4)


@settings(max_examples=3000, deadline=None)
@given(
    pole=st.integers(0, 100),
    start=st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7)),
    step=st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)),
)
def test_block_ends_where_keeping_the_distance_to_every_pole_in_turn_ends(
    pole: int, start: tuple[float, float], step: tuple[float, float]
) -> None:
    # block skips the poles that cannot stop a step; the result is the unskipped walk's, bit for bit.
    field = FieldConfig()
    px, py = list(field.poles.values())[pole % len(field.poles)]
    before = (px + start[0], py + start[1])
    after = (before[0] + step[0], before[1] + step[1])
    p = clamp_to_walls(after, field)
    for other in field.poles.values():
        p = keep_distance(before, p, other, field.stop_pole)
    assert block(before, after, field) == clamp_to_walls(p, field)
