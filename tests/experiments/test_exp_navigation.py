"""Social-navigation metrics on hand-made trajectories whose values are known in closed form."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import pytest

from experiments.data.navigation import (
    AGENT_METRICS,
    PAIR_METRICS,
    STALL_SPEED,
    TASK_METRICS,
    agent_metrics,
    heading_change,
    pair_metrics,
    path_efficiency,
    task_metrics,
    time_to_collision,
)
from experiments.data.schema import COLLISION_DISTANCE, TASK_EXTRA_COLUMNS
from experiments.data.tasks import build_tasks

DT = 0.05


def _ticks(n: int) -> np.ndarray:
    return np.arange(n)


def _no_pause(n: int) -> np.ndarray:
    return np.zeros(n, dtype=bool)


def test_tasks_csv_columns_are_the_metrics_in_interface_order() -> None:
    assert TASK_EXTRA_COLUMNS == ("reached", *TASK_METRICS)
    assert TASK_METRICS[:5] == ("min_distance", "share_intimate", "share_personal", "share_social", "min_ttc")
    assert AGENT_METRICS == ("path_efficiency", "speed_mean", "speed_max", "accel_max", "jerk_mean", "stalled_s", "heading_change")


def test_straight_line_at_constant_speed() -> None:
    n, v = 61, 1.2
    t = _ticks(n) * DT
    m = agent_metrics(v * t, np.full(n, 2.0), np.zeros(n), _ticks(n), _no_pause(n))
    assert m["path_efficiency"] == pytest.approx(1.0, abs=1e-12)
    assert m["speed_mean"] == pytest.approx(v, rel=1e-12) and m["speed_max"] == pytest.approx(v, rel=1e-12)
    assert m["accel_max"] == pytest.approx(0.0, abs=1e-9) and m["jerk_mean"] == pytest.approx(0.0, abs=1e-7)
    assert m["stalled_s"] == 0.0 and m["heading_change"] == 0.0


def test_circle_at_constant_angular_speed() -> None:
    # p = R (cos wt, sin wt): every chord has length 2R sin(w dt / 2); velocity chords turn
    # by w dt from frame to frame, so |a| = 2 |v| sin(w dt / 2) / dt and |jerk| likewise.
    n, radius, omega = 41, 2.0, 0.8
    t = _ticks(n) * DT
    x, y = radius * np.cos(omega * t), radius * np.sin(omega * t)
    yaw = omega * t + np.pi / 2  # facing along the circle
    m = agent_metrics(x, y, yaw, _ticks(n), _no_pause(n))
    s = math.sin(omega * DT / 2)
    speed = 2 * radius * s / DT
    assert m["speed_mean"] == pytest.approx(speed, rel=1e-10) and m["speed_max"] == pytest.approx(speed, rel=1e-10)
    assert m["accel_max"] == pytest.approx(4 * radius * s**2 / DT**2, rel=1e-8)
    assert m["jerk_mean"] == pytest.approx(8 * radius * s**3 / DT**3, rel=1e-6)
    assert m["heading_change"] == pytest.approx((n - 1) * omega * DT, rel=1e-12)
    arc_chord = 2 * radius * math.sin(omega * t[-1] / 2)  # first to last point
    assert m["path_efficiency"] == pytest.approx(arc_chord / ((n - 1) * 2 * radius * s), rel=1e-12)


def test_constant_acceleration_from_rest() -> None:
    # x = a t^2 / 2: frame j's velocity is a (t_j + dt/2) exactly, second differences are a,
    # third differences 0. With a = 0.5 m/s^2 only frame 0 (0.0125 m/s) is below 0.02 m/s.
    n, acc = 50, 0.5
    t = _ticks(n) * DT
    m = agent_metrics(acc * t**2 / 2, np.zeros(n), np.zeros(n), _ticks(n), _no_pause(n))
    frame_mid = t[:-1] + DT / 2
    assert m["speed_mean"] == pytest.approx(acc * frame_mid.mean(), rel=1e-12)
    assert m["speed_max"] == pytest.approx(acc * frame_mid[-1], rel=1e-12)
    assert m["accel_max"] == pytest.approx(acc, rel=1e-9)
    assert m["jerk_mean"] == pytest.approx(0.0, abs=1e-6)
    assert acc * frame_mid[0] < STALL_SPEED < acc * frame_mid[1]
    assert m["stalled_s"] == pytest.approx(DT)
    assert m["path_efficiency"] == pytest.approx(1.0)


def test_turning_on_the_spot_counts_as_heading_change_and_stalled_time() -> None:
    n = 21
    yaw = np.linspace(0.0, np.pi / 2, n)  # a quarter turn at 90 deg/s over 1 s
    m = agent_metrics(np.zeros(n), np.zeros(n), yaw, _ticks(n), _no_pause(n))
    assert m["heading_change"] == pytest.approx(np.pi / 2)
    assert m["stalled_s"] == pytest.approx((n - 1) * DT)
    assert m["speed_max"] == 0.0 and math.isnan(m["path_efficiency"])


def test_heading_change_wraps_across_pi() -> None:
    yaw = np.array([np.pi - 0.1, -np.pi + 0.1, np.pi - 0.1])
    m = agent_metrics(np.zeros(3), np.zeros(3), yaw, _ticks(3), _no_pause(3))
    assert m["heading_change"] == pytest.approx(0.4)


def test_head_on_approach_time_to_collision() -> None:
    # Participant from x=0 at +1 m/s, robot from x=10.01 at -1 m/s: the gap closes at 2 m/s,
    # so at row i (gap d_i = 10.01 - 2 t_i) the time until it is 0.5 m is (d_i - 0.5) / 2.
    n = 90
    t = _ticks(n) * DT
    px, rx = t, 10.01 - t
    zeros = np.zeros(n)
    m = pair_metrics(px, zeros, rx, zeros, _ticks(n), _no_pause(n))
    gap = rx - px
    assert m["min_distance"] == pytest.approx(gap[-1])
    assert m["min_ttc"] == pytest.approx((gap[-1] - COLLISION_DISTANCE) / 2, rel=1e-12)
    for zone, bound in (("intimate", 0.45), ("personal", 1.2), ("social", 3.6)):
        assert m[f"share_{zone}"] == pytest.approx(np.count_nonzero(gap < bound) / n)
    assert m["share_intimate"] == 0.0 and m["share_personal"] == pytest.approx(1 / n)  # only the last gap, 1.11 m


def test_no_time_to_collision_when_passing_wide_or_moving_apart() -> None:
    n = 121  # side by side, 2 m apart, at t = 5 s (row 100)
    t = _ticks(n) * DT
    zeros = np.zeros(n)
    wide = pair_metrics(t, zeros, 10.0 - t, np.full(n, 2.0), _ticks(n), _no_pause(n))  # misses by 2 m > 0.5 m
    apart = pair_metrics(-t, zeros, 3.0 + t, zeros, _ticks(n), _no_pause(n))
    assert math.isnan(wide["min_ttc"]) and math.isnan(apart["min_ttc"])
    assert wide["min_distance"] == pytest.approx(2.0, abs=1e-9) and apart["min_distance"] == pytest.approx(3.0)


def test_time_to_collision_is_zero_inside_the_collision_distance_and_exact_off_axis() -> None:
    d = np.array([[0.3, 0.0], [3.0, 0.4]])
    w = np.array([[1.0, 0.0], [-1.0, 0.0]])
    tau = time_to_collision(d, w, radius=0.5)
    # Row 2: |(3 - tau, 0.4)| = 0.5  ->  3 - tau = 0.3.
    assert tau[0] == 0.0 and tau[1] == pytest.approx(2.7)


def test_a_pause_in_the_middle_adds_no_derivative_path_or_turn() -> None:
    # Both walk straight at 1 m/s; at row 20 the trial resumes after a pause with the robot
    # back home (a 3 m jump, facing another way) and the participant where they were.
    n, k = 40, 20
    t = _ticks(n) * DT
    px = np.where(np.arange(n) < k, t, t - DT)  # no movement over the paused frame
    rx = np.where(np.arange(n) < k, 5.0 - t, 8.0 - (t - t[k]))
    ryaw = np.where(np.arange(n) < k, np.pi, np.pi / 2)
    resumed = np.arange(n) == k
    ticks = _ticks(n)  # a pause does not advance tick
    m = task_metrics(px=px, py=np.zeros(n), p_yaw=np.zeros(n), rx=rx, ry=np.zeros(n), r_yaw=ryaw, ticks=ticks, resumed=resumed)
    assert m["r_speed_max"] == pytest.approx(1.0) and m["r_accel_max"] == pytest.approx(0.0, abs=1e-9)
    assert m["p_speed_max"] == pytest.approx(1.0) and m["p_stalled_s"] == 0.0
    assert m["r_path_efficiency"] == pytest.approx(1.0) and m["p_path_efficiency"] == pytest.approx(1.0)
    assert m["r_heading_change"] == 0.0
    assert m["min_ttc"] == pytest.approx(min((rx - px)[1:k].min(), (rx - px)[k + 1 :].min()) / 2 - 0.25)
    # Without the resumed flag the jump would count: the mask is what keeps it out.
    raw = agent_metrics(rx, np.zeros(n), ryaw, ticks, np.zeros(n, bool))
    assert raw["speed_max"] > 50 and raw["heading_change"] == pytest.approx(np.pi / 2)


def test_a_missed_tick_is_not_differentiated_across() -> None:
    # Constant 1 m/s with tick 10 missing: positions still advance by 2 ticks' worth there.
    ticks = np.r_[0:10, 11:30]
    x = ticks * DT
    m = agent_metrics(x, np.zeros_like(x), np.zeros_like(x), ticks, np.zeros(len(ticks), bool))
    assert m["speed_max"] == pytest.approx(1.0) and m["speed_mean"] == pytest.approx(1.0)
    assert m["accel_max"] == pytest.approx(0.0, abs=1e-9) and m["stalled_s"] == 0.0
    assert m["path_efficiency"] == pytest.approx(1.0)


def test_no_robot_in_familiarization_leaves_robot_and_pair_metrics_empty() -> None:
    n = 30
    t = _ticks(n) * DT
    nan = np.full(n, np.nan)
    m = task_metrics(px=t, py=np.zeros(n), p_yaw=np.zeros(n), rx=nan, ry=nan, r_yaw=nan, ticks=_ticks(n), resumed=_no_pause(n))
    assert all(math.isnan(m[k]) for k in PAIR_METRICS)
    assert all(math.isnan(m[f"r_{k}"]) for k in AGENT_METRICS)
    assert m["p_speed_mean"] == pytest.approx(1.0)


def test_a_still_robot_has_zero_speed_no_path_and_is_stalled_throughout() -> None:
    n = 30
    t = _ticks(n) * DT
    m = task_metrics(
        px=t, py=np.zeros(n), p_yaw=np.zeros(n), rx=np.full(n, 4.0), ry=np.zeros(n), r_yaw=np.full(n, np.pi),
        ticks=_ticks(n), resumed=_no_pause(n),
    )  # fmt: skip
    assert m["r_speed_mean"] == 0.0 and m["r_accel_max"] == 0.0 and m["r_jerk_mean"] == 0.0
    assert m["r_stalled_s"] == pytest.approx((n - 1) * DT) and m["r_heading_change"] == 0.0
    assert math.isnan(m["r_path_efficiency"])
    # Walking at 1 m/s straight at it: gap 4 - t_i, collision distance reached after (gap - 0.5) / 1 s.
    assert m["min_ttc"] == pytest.approx(4.0 - t[-1] - 0.5) and m["min_distance"] == pytest.approx(4.0 - t[-1])


def test_build_tasks_writes_the_metrics_of_each_task() -> None:
    n = 20
    t = _ticks(n) * DT
    rows = pd.DataFrame(
        {
            "participant_id": "P1", "trial": 1, "condition": "RW", "psi": np.nan, "phase": "trial",
            "task": np.r_[[1] * 10, [2] * 10], "target": "pole:3", "target_x": 7.0, "target_y": 0.0,
            "tick": _ticks(n), "t": t, "wall_time": 1e9 + t, "px": t, "py": 0.0, "p_yaw": 0.0, "p_face_yaw": 0.0,
            "rx": 3.0, "ry": 0.0, "r_yaw": 0.0, "r_c": np.nan, "r_a": np.nan, "est_c": np.nan, "est_a": np.nan,
            "keys": "W", "event": "",
        }
    )  # fmt: skip
    tasks = build_tasks(rows)
    assert list(tasks.columns[-len(TASK_METRICS) :]) == list(TASK_METRICS)
    for i, (a, b) in enumerate(((0, 10), (10, 20))):
        want = task_metrics(
            px=t[a:b], py=np.zeros(10), p_yaw=np.zeros(10), rx=np.full(10, 3.0), ry=np.zeros(10), r_yaw=np.zeros(10),
            ticks=_ticks(n)[a:b], resumed=np.zeros(10, bool),
        )  # fmt: skip
        got = tasks.iloc[i]
        for k in TASK_METRICS:
            assert got[k] == pytest.approx(want[k], nan_ok=True), k
    assert tasks["min_distance"].iloc[1] == pytest.approx(3.0 - t[19])


def test_time_to_collision_at_exactly_the_collision_distance_is_zero() -> None:
    # Touching (|d| = radius) counts as already in collision, also when moving apart; just
    # outside it and moving apart, never. radius 0.4 and 1.5 tell radius**2 from 2*radius or radius**3.
    for radius in (0.4, 1.5):
        d = np.array([[radius, 0.0], [0.0, -radius], [radius * 1.01, 0.0]])
        w = np.array([[1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
        tau = time_to_collision(d, w, radius=radius)
        assert tau[0] == 0.0 and tau[1] == 0.0 and np.isnan(tau[2]), (radius, tau)


def _walk_with_a_pause(n: int = 12, k: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A robot walking along x, sent home at row k by a pause (the tick does not advance)."""
    t = _ticks(n) * DT
    x = np.where(np.arange(n) < k, 5.0 - t, 8.0 - (t - t[k]))
    yaw = np.where(np.arange(n) < k, np.pi, np.pi / 2)
    return x, yaw, _ticks(n), np.arange(n) == k


def test_resumed_flags_given_as_zeros_and_ones_act_as_booleans() -> None:
    # SQLite stores a boolean as 0 or 1, so a reader may hand the flags over as integers.
    x, yaw, ticks, resumed = _walk_with_a_pause()
    y = np.zeros_like(x)
    expected = agent_metrics(x, y, yaw, ticks, resumed)
    assert expected["speed_max"] == pytest.approx(1.0)  # the jump home is not a frame
    np.testing.assert_equal(agent_metrics(x, y, yaw, ticks, resumed.astype(np.int64)), expected)
    np.testing.assert_equal(agent_metrics(x, y, yaw, ticks, [int(r) for r in resumed]), expected)


def test_ticks_and_flags_of_unequal_length_are_refused_saying_so() -> None:
    with pytest.raises(ValueError, match=r"^ticks and resumed must be 1-D arrays of equal length$"):
        agent_metrics(np.zeros(3), np.zeros(3), np.zeros(3), _ticks(3), np.zeros(2, bool))
    with pytest.raises(ValueError, match=r"^ticks and resumed must be 1-D arrays of equal length$"):
        pair_metrics(np.zeros(2), np.zeros(2), np.ones(2), np.ones(2), _ticks(2), np.zeros(3, bool))


def test_positions_not_one_per_row_are_refused_saying_so() -> None:
    with pytest.raises(ValueError, match=r"^positions must have one entry per row \(4\), got shape \(3, 2\)$"):
        agent_metrics(np.zeros(3), np.zeros(3), np.zeros(4), _ticks(4), np.zeros(4, bool))


def test_a_missing_position_or_yaw_given_as_none_counts_as_missing() -> None:
    # Rows read from SQLite give NULL as None.
    x, yaw, ticks, resumed = _walk_with_a_pause()
    y = np.zeros_like(x)
    x_nan, yaw_nan = x.copy(), yaw.copy()
    x_nan[3] = yaw_nan[3] = np.nan
    x_none, y_none, yaw_none = list(x_nan), list(y), list(yaw_nan)
    x_none[3] = y_none[3] = yaw_none[3] = None
    expected = agent_metrics(x_nan, y, yaw_nan, ticks, resumed)
    assert expected["speed_max"] == pytest.approx(1.0) and math.isnan(expected["path_efficiency"])
    np.testing.assert_equal(agent_metrics(x_none, y_none, yaw_none, ticks, resumed), expected)
    np.testing.assert_equal(agent_metrics(x_nan, y_none, yaw_nan, ticks, resumed), expected)
    p = np.arange(len(x)) * DT
    np.testing.assert_equal(pair_metrics(p, y, x_none, y_none, ticks, resumed), pair_metrics(p, y, x_nan, y, ticks, resumed))


def test_a_straight_frame_of_one_millimetre_has_path_efficiency_one() -> None:
    # docs/DATA.md: NaN only for a path *shorter* than 1 mm.
    assert path_efficiency(np.array([[0.0, 0.0], [0.001, 0.0]]), np.array([True])) == 1.0
    assert path_efficiency(np.array([[2.0, 1.0], [2.0, 3.0]]), np.array([True])) == 1.0
    assert math.isnan(path_efficiency(np.array([[0.0, 0.0], [0.0009, 0.0]]), np.array([True])))


def test_path_efficiency_sums_the_chord_of_each_stretch_between_pauses() -> None:
    # Stretch 1: (0,0) -> (1,0) -> (1,1), chord sqrt 2; a pause; stretch 2: (5,5) -> (6,5), chord 1.
    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [5.0, 5.0], [6.0, 5.0]])
    cont = np.array([True, True, False, True])
    assert path_efficiency(p, cont) == pytest.approx((math.sqrt(2.0) + 1.0) / 3.0)


def test_path_efficiency_of_a_straight_walk_never_exceeds_one() -> None:
    rng = np.random.default_rng(0)
    ratios = []
    for _ in range(300):
        t = np.sort(rng.random(int(rng.integers(3, 30))))
        p = np.outer(t, rng.normal(size=2)) + rng.normal(size=2)
        ratios.append(np.hypot(*(p[-1] - p[0])) / np.hypot(*np.diff(p, axis=0).T).sum())
        e = path_efficiency(p, np.ones(len(p) - 1, bool))
        assert e == pytest.approx(1.0) and e <= 1.0
    assert max(ratios) > 1.0  # the rounding this guards against does occur in the sample


def test_heading_change_is_nan_when_no_frame_has_both_yaws() -> None:
    assert math.isnan(heading_change([np.nan, 0.0, np.nan], np.array([True, True])))
    assert math.isnan(heading_change([0.0, 1.0], np.array([False])))
    assert heading_change([0.0, 1.0, np.nan], np.array([True, True])) == pytest.approx(1.0)


def test_a_task_without_a_one_tick_frame_has_no_speed_figures_and_warns_of_nothing() -> None:
    ticks = np.array([0, 2, 4, 6])  # every frame spans a missed tick
    x = ticks * DT
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = agent_metrics(x, np.zeros(4), np.zeros(4), ticks, np.zeros(4, bool))
    for key in ("speed_mean", "speed_max", "accel_max", "jerk_mean", "stalled_s"):
        assert math.isnan(m[key]), key
    assert m["path_efficiency"] == pytest.approx(1.0) and m["heading_change"] == 0.0


def test_moving_exactly_one_millimetre_per_tick_is_not_stalled() -> None:
    # docs/DATA.md: stalled means slower than 1 mm per tick.
    n = 5
    x = np.arange(n) * 0.001
    m = agent_metrics(x, np.zeros(n), np.zeros(n), _ticks(n), np.zeros(n, bool))
    assert m["speed_mean"] == pytest.approx(STALL_SPEED) and m["speed_max"] == pytest.approx(STALL_SPEED)
    assert m["stalled_s"] == 0.0


def test_a_path_grazing_the_collision_distance_has_its_time_to_collision_at_the_touch() -> None:
    r = 0.5
    d = np.array([[-5.0, r]])  # the robot passes at exactly r, 5 m ahead along x at 1 m/s
    assert time_to_collision(d, np.array([[1.0, 0.0]]), radius=r)[0] == pytest.approx(5.0)


def test_a_distance_exactly_at_a_zones_bound_is_outside_that_zone() -> None:
    # docs/DATA.md: the share of rows with the distance *below* the bound.
    n = 4
    px = np.zeros(n)
    rx = np.array([0.45, 0.45, 1.0, 1.0])
    m = pair_metrics(px, np.zeros(n), rx, np.zeros(n), _ticks(n), np.zeros(n, bool))
    assert m["share_intimate"] == 0.0 and m["share_personal"] == 1.0


def test_a_pair_already_within_the_collision_distance_has_time_to_collision_zero_even_with_its_velocity_unknown() -> None:
    # A row after a pause or a missed tick has no velocity (NaN). Being within the distance
    # needs none: 0, as DATA.md defines it. Outside it, the course is unknown: NaN.
    d = np.array([[0.3, 0.0], [0.0, 0.5], [2.0, 0.0], [np.nan, np.nan]])
    w = np.full((4, 2), np.nan)
    tau = time_to_collision(d, w, radius=0.5)
    assert tau[0] == 0.0 and tau[1] == 0.0 and np.isnan(tau[2]) and np.isnan(tau[3]), tau
    # And so a task that touches only at such a row (its last, after a pause) has min_ttc 0.
    n, k = 5, 4
    px, rx = np.zeros(n), np.where(np.arange(n) < k, 3.0, 0.3)
    m = pair_metrics(px, np.zeros(n), rx, np.zeros(n), _ticks(n), np.arange(n) == k)
    assert m["min_ttc"] == 0.0 and m["min_distance"] == pytest.approx(0.3)
