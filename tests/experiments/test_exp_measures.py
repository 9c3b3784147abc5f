"""a_void and path length (docs/DATA.md, Measures) on walks whose values are known by hand."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import pytest

from experiments.data.measures import (
    PER_TRIAL_COLUMNS,
    a_void,
    frame_abs_sin,
    path_length,
    per_trial,
)


def test_straight_walk_to_the_pole_gives_zero() -> None:
    x = np.linspace(0.0, 6.0, 101)
    y = 0.5 * x  # straight line through the pole at (7, 3.5)
    assert a_void(x, y, np.full_like(x, 7.0), np.full_like(x, 3.5)) == pytest.approx(0.0, abs=1e-12)


def test_walk_at_right_angles_to_the_target_gives_one() -> None:
    # Walk along +y while the target sits 5 m along +x of every frame's start position
    # (the target is taken at the frame start), so every frame is exactly perpendicular.
    y = np.arange(0.0, 3.0, 0.06)
    x = np.zeros_like(y)
    assert a_void(x, y, x + 5.0, y) == pytest.approx(1.0, abs=1e-12)


def test_zig_zag_with_a_moving_target_gives_its_known_value() -> None:
    # Moves (1,1), (1,-1), (2,0) with the target always straight along +x:
    # |sin| = 1/sqrt2, 1/sqrt2, 0  ->  mean sqrt2 / 3.
    x = np.array([0.0, 1.0, 2.0, 4.0])
    y = np.array([0.0, 1.0, 0.0, 0.0])
    assert a_void(x, y, x + 10.0, y) == pytest.approx(math.sqrt(2) / 3, abs=1e-12)


def test_zig_zag_to_a_fixed_pole_gives_its_known_value() -> None:
    # Pole at (4, 0). Frame 1: move (1,1), to pole (4,0): |cross| = 4, |m| |u| = sqrt2 * 4 -> 1/sqrt2.
    # Frame 2: from (1,1) move (1,-1), to pole (3,-1): |1*-1 - (-1)*3| = 2, sqrt2 * sqrt10 -> 1/sqrt5.
    # Frame 3: from (2,0) move (1,1), to pole (2,0): |1*0 - 1*2| = 2, sqrt2 * 2 -> 1/sqrt2.
    x = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 1.0, 0.0, 1.0])
    want = (2 / math.sqrt(2) + 1 / math.sqrt(5)) / 3
    assert a_void(x, y, np.full(4, 4.0), np.zeros(4)) == pytest.approx(want, abs=1e-12)


def test_frames_without_movement_are_skipped() -> None:
    # The right-angle walk again, with standing still and sub-millimetre jitter in between:
    # skipped frames must not pull the mean towards 0.
    y = np.array([0.0, 0.06, 0.06, 0.06 + 4e-4, 0.12, 0.12, 0.18])
    x = np.zeros_like(y)
    s = frame_abs_sin(x, y, x + 5.0, y)
    assert np.isnan(s[[1, 2, 4]]).all()
    assert a_void(x, y, x + 5.0, y) == pytest.approx(1.0, abs=1e-12)


def test_a_task_that_never_moves_has_no_a_void() -> None:
    z = np.zeros(5)
    assert math.isnan(a_void(z, z, z + 3.0, z))


def test_the_frame_across_a_pause_is_skipped() -> None:
    # Straight walk along +x to a pole far along +x, except one frame (the jump at a pause)
    # which is at right angles; masked out it leaves a_void 0.
    x = np.array([0.0, 0.06, 0.06, 0.12])
    y = np.array([0.0, 0.0, 1.0, 1.0])
    tx, ty = x + 10.0, y
    assert a_void(x, y, tx, ty) == pytest.approx(1 / 3)
    assert a_void(x, y, tx, ty, valid_mask=[True, False, True]) == pytest.approx(0.0, abs=1e-12)
    assert path_length(x, y, valid_mask=[True, False, True]) == pytest.approx(0.12)


def test_path_length_sums_step_lengths() -> None:
    assert path_length([0.0, 3.0, 3.0], [0.0, 4.0, 0.0]) == pytest.approx(9.0)
    assert path_length([1.0], [2.0]) == 0.0


def test_valid_mask_must_have_one_entry_per_frame() -> None:
    with pytest.raises(ValueError, match="one entry per frame"):
        a_void([0, 1, 2], [0, 0, 0], [5, 5, 5], [0, 0, 0], valid_mask=[True])


def test_per_trial_means_pole_a_void_and_object_movement_of_trial_rows_only() -> None:
    rows = [
        ("P1", 1, "psi=0.01", 0.01, "trial", 1, "pole:3", 3.0, 0.2),
        ("P1", 1, "psi=0.01", 0.01, "trial", 2, "object", 5.0, np.nan),
        ("P1", 1, "psi=0.01", 0.01, "trial", 3, "pole:0", 4.0, 0.4),
        ("P1", 1, "psi=0.01", 0.01, "trial", 4, "object", 7.0, np.nan),
        ("P1", 0, "", np.nan, "practice", 1, "pole:0", 9.0, 0.9),
        ("P2", 1, "RW", np.nan, "trial", 1, "pole:3", 3.0, 0.1),
    ]
    tasks = pd.DataFrame(rows, columns=["participant_id", "trial", "condition", "psi", "phase", "task", "target", "path_length", "a_void"])
    pt = per_trial(tasks).set_index(["participant_id", "trial"])
    assert list(pt.index) == [("P1", 1), ("P2", 1)]
    assert pt.loc[("P1", 1), "a_void"] == pytest.approx(0.3)
    assert pt.loc[("P1", 1), "movement"] == pytest.approx(6.0)
    assert pt.loc[("P1", 1), "n_pole"] == 2 and pt.loc[("P1", 1), "n_object"] == 2
    assert math.isnan(pt.loc[("P2", 1), "movement"])


def test_a_target_moving_in_y_is_taken_at_the_frames_start() -> None:
    # Walk straight along +x while the target moves along +y: (10, 0), (10, 10), (10, 20).
    # Frame 0 from (0, 0) to the target (10, 0): along the move, |sin| = 0.
    # Frame 1 from (1, 0) to the target (10, 10): |cross((1, 0), (9, 10))| / sqrt(181) = 10 / sqrt(181).
    # (Taking the target's y at the frame's end would give 10/sqrt(200) and 20/sqrt(481).)
    x, y = np.array([0.0, 1.0, 2.0]), np.zeros(3)
    tx, ty = np.full(3, 10.0), np.array([0.0, 10.0, 20.0])
    s = frame_abs_sin(x, y, tx, ty)
    assert s == pytest.approx([0.0, 10 / math.sqrt(181)], abs=1e-12)
    assert a_void(x, y, tx, ty) == pytest.approx(5 / math.sqrt(181), abs=1e-12)


def test_a_target_moving_in_x_and_y_against_a_per_frame_angle() -> None:
    # An independent reference: the angle between move and target direction by arctan2.
    rng = np.random.default_rng(4)
    x, y = np.cumsum(rng.normal(0, 0.05, 40)), np.cumsum(rng.normal(0, 0.05, 40))
    tx, ty = 3 + np.cumsum(rng.normal(0, 0.1, 40)), -2 + np.cumsum(rng.normal(0, 0.1, 40))
    ang = np.arctan2(np.diff(y), np.diff(x)) - np.arctan2(ty[:-1] - y[:-1], tx[:-1] - x[:-1])
    assert frame_abs_sin(x, y, tx, ty) == pytest.approx(np.abs(np.sin(ang)), abs=1e-12)


TASK_FIELDS = ["participant_id", "trial", "condition", "psi", "phase", "task", "target", "path_length", "a_void"]


@pytest.mark.filterwarnings("error")  # no mean of an empty selection on the way
def test_per_trial_is_the_whole_table_sorted_by_participant_and_trial() -> None:
    rows = [
        ("P2", 2, "RW", np.nan, "trial", 1, "object", 8.0, np.nan),  # no pole task: a_void NaN
        ("P1", 2, "psi=0.005", 0.005, "trial", 1, "pole:4", 2.0, 0.5),  # no object task: movement NaN
        ("P1", 1, "psi=0.01", 0.01, "trial", 1, "pole:3", 3.0, np.nan),  # pole task without a counted frame
        ("P1", 1, "psi=0.01", 0.01, "trial", 2, "pole:0", 3.0, 0.25),
    ]
    pt = per_trial(pd.DataFrame(rows, columns=TASK_FIELDS))
    want = pd.DataFrame(
        [
            ("P1", 1, "psi=0.01", 0.01, 0.25, np.nan, 1, 0),
            ("P1", 2, "psi=0.005", 0.005, 0.5, np.nan, 1, 0),
            ("P2", 2, "RW", np.nan, np.nan, 8.0, 0, 1),
        ],
        columns=list(PER_TRIAL_COLUMNS),
    )
    pd.testing.assert_frame_equal(pt, want, check_dtype=False)


def test_per_trial_of_no_trial_rows_is_an_empty_table_with_the_columns() -> None:
    tasks = pd.DataFrame([("P1", 0, "", np.nan, "practice", 1, "pole:0", 9.0, 0.9)], columns=TASK_FIELDS)
    pt = per_trial(tasks)
    assert pt.empty and list(pt.columns) == list(PER_TRIAL_COLUMNS)


@pytest.mark.filterwarnings("error")
def test_a_task_without_rows_or_frames_has_no_a_void_and_no_warning() -> None:
    empty = np.array([])
    assert frame_abs_sin(empty, empty, empty, empty).shape == (0,)
    assert math.isnan(a_void(empty, empty, empty, empty))
    one = np.array([1.0])
    assert math.isnan(a_void(one, one, one + 2.0, one))  # one row: no frame


def test_a_missing_position_given_as_none_is_skipped_like_nan() -> None:
    # Rows read from SQLite give NULL as None: the position is missing, not an error.
    x_nan, y_nan = [0.0, 1.0, np.nan, 3.0, 4.0], [0.0, 0.0, np.nan, 0.0, 0.0]
    x_none, y_none = [0.0, 1.0, None, 3.0, 4.0], [0.0, 0.0, None, 0.0, 0.0]
    tx, ty = np.array([0.0, 0.0, 0.0, 3.0, 3.0]), np.full(5, 10.0)
    expected = a_void(x_nan, y_nan, tx, ty)
    assert expected == pytest.approx(1.0)  # frames 0 and 3 only, each at right angles to its target
    assert a_void(x_none, y_none, tx, ty) == pytest.approx(expected)
    assert a_void(x_none, y_nan, tx, ty) == pytest.approx(expected)
    assert a_void(x_nan, y_none, tx, ty) == pytest.approx(expected)
    valid = np.array([True, False, False, True])
    assert path_length(x_none, y_none, valid) == pytest.approx(2.0)


def test_positions_of_unequal_length_are_refused_saying_so() -> None:
    with pytest.raises(ValueError, match=r"^px and py must be 1-D arrays of equal length$"):
        path_length([0.0, 1.0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"^px and py must be 1-D arrays of equal length$"):
        a_void([0.0, 1.0, 2.0], [0.0, 1.0], [5.0] * 3, [5.0] * 3)


def test_a_valid_mask_of_zeros_and_ones_selects_the_same_frames_as_booleans() -> None:
    x, y = [0.0, 1.0, 3.0, 6.0], [0.0, 0.0, 0.0, 0.0]
    assert path_length(x, y, [1, 0, 1]) == pytest.approx(4.0)
    assert path_length(x, y, np.array([1, 0, 1], dtype=np.int64)) == pytest.approx(4.0)
    s = frame_abs_sin(x, [0.0, 0.0, 1.0, 1.0], [9.0] * 4, [9.0] * 4, [0, 1, 1])
    assert math.isnan(s[0]) and not np.isnan(s[1:]).any()


def test_a_frame_moving_exactly_one_millimetre_counts() -> None:
    # docs/DATA.md: frames moving *less* than 1 mm are skipped.
    s = frame_abs_sin([0.0, 0.001], [0.0, 0.0], [0.0, 0.0], [5.0, 5.0])
    assert s[0] == pytest.approx(1.0)


def test_frames_within_a_metre_of_the_target_count() -> None:
    s = frame_abs_sin([0.0, 0.1, 0.2], [0.0, 0.0, 0.0], [0.0] * 3, [0.5] * 3)
    assert s[0] == pytest.approx(1.0)
    assert s[1] == pytest.approx(0.5 / math.hypot(0.1, 0.5))


def test_a_frame_starting_at_the_target_is_skipped_without_a_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = frame_abs_sin([0.0, 1.0, 2.0], [0.0, 0.0, 1.0], [0.0] * 3, [0.0] * 3)
    assert math.isnan(s[0]) and s[1] == pytest.approx(math.sqrt(0.5))
