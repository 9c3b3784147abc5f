"""Key integration and the tick's row, without a server (pure functions of app/session.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from app.schemas import ParticipantCreate
from app.session import KeyInput, integrate, make_phase, restore_phase, sample_row
from app.settings import Settings
from app.storage import Store
from experiments.schema import SAMPLE_COLUMNS
from model.geometry import Pose

S = Settings()
START = Pose(-6.4, 0.0, 0.0)


def test_walking_and_turning_follow_the_key_times() -> None:
    p, held = integrate(START, "", [(0.0, "W")], 0.0, 1.0, S, None)
    assert (p.x, p.y, p.yaw) == pytest.approx((-5.2, 0.0, 0.0)) and held == "W"
    # A 20 ms tap inside one tick moves 2.4 cm, not a whole tick's 6 cm.
    p, held = integrate(START, "", [(0.010, "W"), (0.030, "")], 0.0, 0.05, S, None)
    assert p.x - START.x == pytest.approx(1.2 * 0.02) and held == ""
    p, _ = integrate(START, "A", [], 0.0, 0.5, S, None)
    assert p.yaw == pytest.approx(math.pi / 4) and (p.x, p.y) == (START.x, START.y)
    p, _ = integrate(Pose(0.0, 2.0, 0.0), "S", [], 0.0, 1.0, S, None)
    assert p.x == pytest.approx(-0.6)
    p, _ = integrate(START, "WS", [], 0.0, 1.0, S, None)
    assert p == START  # opposite keys cancel
    # Events stamped before the period (late messages) apply from its start, never before.
    p, _ = integrate(START, "", [(-5.0, "W")], 0.0, 0.05, S, None)
    assert p.x - START.x == pytest.approx(0.06)


def test_walls_poles_and_the_robot_block_the_avatar() -> None:
    p, _ = integrate(Pose(0.0, 2.0, math.pi), "W", [], 0.0, 10.0, S, None)
    assert p.x == pytest.approx(-8.0 + S.field.wall_margin)  # the west wall
    p, _ = integrate(START, "S", [], 0.0, 1.0, S, None)
    assert p.x == pytest.approx(-7.0 + S.field.stop_pole)  # backing into pole 1
    p, _ = integrate(Pose(-4.0, 0.0, 0.0), "W", [], 0.0, 5.0, S, (0.0, 0.0))
    assert p.x == pytest.approx(-S.field.stop_robot)  # stopped 0.5 m before the robot
    p, _ = integrate(Pose(5.0, 0.0, 0.0), "W", [], 0.0, 5.0, S, None)
    assert math.hypot(p.x - 7.0, p.y) >= S.field.stop_pole - 1e-9


def test_keys_column_lists_keys_held_during_the_tick() -> None:
    k = KeyInput()
    k.reset(0.0)
    k.change("W", 0.01)
    k.change("WA", 0.02)
    k.change("A", 0.03)
    k.change("", 0.04)
    assert k.held_during(0.05) == "WA"
    k.advance(0.05, "")
    assert k.held_during(0.10) == ""
    k.change("D", 0.05)  # stamped at the boundary: held for the whole next tick
    assert k.held_during(0.10) == "D"
    k.advance(0.10, "D")
    k.change("", 0.10)  # released exactly at the boundary: not held in the new tick
    assert k.held_during(0.15) == ""


def test_restore_after_a_crash_continues_the_task(tmp_path: Path) -> None:
    st = Store(Settings(data=tmp_path))
    try:
        rec = st.create_participant(ParticipantCreate(id="C", conditions="psi=0.01", skip_familiarization=True, skip_practice=True))
        ph = st.phase("C", "trial", 1)
        assert ph is not None
        state = make_phase(S, rec, ph)
        last = {"task": 3, "tick": 417, "px": 1.0, "py": 2.0, "p_yaw": 0.5, "event": ""}
        restore_phase(state, last)
        rec1 = state.run.step(Pose(1.0, 2.0, 0.5))
        row = dict(zip(SAMPLE_COLUMNS, sample_row("C", state, rec1, 0.0, 0.5, "", ["resumed"])))
        assert (row["task"], row["tick"], row["event"]) == (3, 418, "resumed")  # no second task_start
        assert math.hypot(row["rx"], row["ry"]) <= 0.8 * 0.05 + 1e-9  # robot from home
        state2 = make_phase(S, rec, ph)
        restore_phase(state2, {**last, "event": "reached"})
        assert state2.run.task_index == 3  # the reached task is over: the next one starts
        rec2 = state2.run.step(Pose(1.0, 2.0, 0.5))
        assert "task_start" in rec2.events and rec2.task == 4
    finally:
        st.close()


def test_rows_have_the_spec_columns_and_empty_robot_state_outside_trials(tmp_path: Path) -> None:
    st = Store(Settings(data=tmp_path))
    try:
        rec = st.create_participant(ParticipantCreate(id="F", conditions="RW"))
        fam = make_phase(S, rec, st.phase("F", "familiarization", 0))  # type: ignore[arg-type]
        r = dict(zip(SAMPLE_COLUMNS, sample_row("F", fam, fam.run.step(START), 1.0, 0.0, "W", [])))
        assert r["condition"] == "" and r["psi"] is None and r["rx"] is None and r["r_c"] is None
        assert r["event"] == "task_start" and r["keys"] == "W" and r["t"] == 0.0
        tr = make_phase(S, rec, st.phase("F", "trial", 1))  # type: ignore[arg-type]
        r = dict(zip(SAMPLE_COLUMNS, sample_row("F", tr, tr.run.step(START), 1.0, 0.0, "", ["focus_lost"])))
        assert r["condition"] == "RW" and r["psi"] is None and r["rx"] == pytest.approx(0.0, abs=0.05)
        assert r["event"] == "task_start;focus_lost" and r["trial"] == 1
        assert np.isfinite([r["target_x"], r["target_y"]]).all()
    finally:
        st.close()
