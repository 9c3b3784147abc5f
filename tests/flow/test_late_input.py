"""Input that reaches the server late is put where it happened; a stick walks like the keys, never faster.

The page stamps each input change when it happened; the network delivers it up to one
one-way delay later, often after the tick it belongs to. The next tick then re-integrates
from the checkpoint before the change, so from then on the logged pose is the one the
page drew (the page integrates the same way, static/client/kinematics.js).
"""

from __future__ import annotations

import math

import pytest

from app.flow.avatar import Held, integrate, motion
from flows import SETTINGS, Clock, fresh, start

F = SETTINGS.field


def _walk(changes: list[tuple[float, str, float]], ticks: int):
    """A familiarization walk: each change (keys, stamped at `when` s after the start,
    delivered `late` s after that), as the live side hands them to the flow."""
    flow, clock = fresh(), Clock()
    start(flow, clock)
    t0 = clock.mono
    poses = []
    pending = sorted((t0 + when + late, t0 + when, keys) for when, keys, late in changes)
    for _ in range(ticks):
        t_next = clock.mono + 0.05
        while pending and pending[0][0] <= t_next:
            _, stamped, keys = pending.pop(0)
            flow.key_change(keys, stamped)
        res = flow.tick(*clock.tick())
        poses.append(res.record.participant)
    return poses


@pytest.mark.parametrize("late", [0.013, 0.049, 0.075, 0.16, 0.3])
def test_a_late_change_ends_where_the_same_change_on_time_ends(late: float) -> None:
    plan = [(0.02, "W"), (0.31, "WA"), (0.77, "A"), (1.03, "")]
    on_time = _walk([(w, k, 0.0) for w, k in plan], 40)
    delayed = _walk([(w, k, late) for w, k in plan], 40)
    # After the last change has arrived (and its tick re-integrated), the paths agree.
    settled = math.ceil((1.03 + late) / 0.05) + 1
    for a, b in zip(on_time[settled:], delayed[settled:]):
        assert (b.x, b.y, b.yaw) == pytest.approx((a.x, a.y, a.yaw), abs=1e-9)
    # Before that, a delayed row differs by at most what the delay walked (and turned).
    for a, b in zip(on_time, delayed):
        assert math.hypot(a.x - b.x, a.y - b.y) <= F.walk_speed * late + 1e-6


def test_a_change_stamped_long_before_it_arrived_gains_at_most_the_rewind_window() -> None:
    # A page that back-dates its key press by 10 s walks no further than input_rewind more.
    window = SETTINGS.input_rewind
    honest = _walk([(1.0, "W", 0.0), (1.5, "", 0.0)], 50)
    backdated = _walk([(1.0 - 10.0, "W", 10.0), (1.5, "", 0.0)], 50)
    gained = (backdated[-1].x - backdated[0].x) - (honest[-1].x - honest[0].x)
    assert 0.0 < gained <= F.walk_speed * window + 1e-6


def test_a_stick_walks_at_its_fraction_of_the_keyboard_speed() -> None:
    assert motion(Held(fwd=0.5), F) == pytest.approx((0.5 * F.walk_speed, 0.0))
    assert motion(Held(fwd=-0.5), F) == pytest.approx((-0.5 * F.back_speed, 0.0))
    assert motion(Held(turn=-0.25), F) == pytest.approx((0.0, -0.25 * F.turn_speed))
    # Keys and a full stick together are never faster than the keys alone.
    assert motion(Held("WA", fwd=1.0, turn=1.0), F) == pytest.approx((F.walk_speed, F.turn_speed))
    assert motion(Held("S", fwd=-1.0), F) == pytest.approx((-F.back_speed, 0.0))
    # Opposite stick and key cancel like opposite keys.
    assert motion(Held("W", fwd=-1.0), F)[0] == pytest.approx(F.walk_speed - F.back_speed)


def test_the_flow_integrates_a_stick_and_logs_it() -> None:
    flow, clock = fresh(), Clock()
    start(flow, clock)
    x0 = flow.pose.x
    flow.stick_change(0.5, 0.0, clock.mono)
    rows = [flow.tick(*clock.tick()).row for _ in range(20)]
    assert flow.pose.x - x0 == pytest.approx(0.5 * F.walk_speed * 1.0, abs=1e-9)
    assert (rows[-1].stick_fwd, rows[-1].stick_turn) == (0.5, 0.0)
    pose, _ = integrate(flow.pose, Held(fwd=0.5), [], 0.0, 1.0, F, None)
    assert pose.x - flow.pose.x == pytest.approx(0.5 * F.walk_speed, abs=1e-9)


def test_a_tap_that_arrives_after_its_row_marks_the_row_that_puts_it_back() -> None:
    # W is held; inside one tick the participant lets go and presses again (a tap), and both
    # changes reach the server after that tick's row was logged. That row walked the whole
    # 50 ms; the next one puts the gap where it happened, so its step is short by the gap and
    # it says so (`late_input`), which a step-length analysis needs to leave such rows out.
    flow, clock = fresh(), Clock()
    start(flow, clock)
    t0 = clock.mono
    flow.key_change("W", t0 + 0.001)
    rows = [flow.tick(*clock.tick()).row for _ in range(10)]
    tap = clock.mono - 0.04  # inside the tick just logged
    flow.key_change("", tap)
    flow.key_change("W", tap + 0.02)
    rows += [flow.tick(*clock.tick()).row for _ in range(5)]
    events = [r.sample.event for r in rows]
    assert "late_input" in events[10] and not any("late_input" in e for e in events[:10] + events[11:])
    xs = [r.sample.px for r in rows]
    assert xs[10] - xs[9] == pytest.approx(F.walk_speed * (0.05 - 0.02), abs=1e-9)
    assert xs[11] - xs[10] == pytest.approx(F.walk_speed * 0.05, abs=1e-9)
