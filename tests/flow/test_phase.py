"""One phase under way: its robot, its rows, and where it continues after a crash."""

from __future__ import annotations

import math

import numpy as np

from app.flow import make_phase, restore_phase
from app.flow.phase import PhaseState
from app.schemas import LastSample
from experiments.data.records import stored_row
from experiments.data.schema import SERVER_SAMPLE_COLUMNS
from flows import FAM, SETTINGS, plan_for, trial
from model.geometry import Pose
from model.trial import TickRecord

START = Pose(*SETTINGS.field.start)


def sample_row(pid: str, ph: PhaseState, rec: TickRecord, wall: float, face: float, keys: str, extra: list[str]) -> tuple[object, ...]:
    """The cells the flow's tick stores for `rec` in phase `ph` (`ParticipantFlow.tick`)."""
    return stored_row(
        rec, participant_id=pid, trial=ph.trial, condition=ph.label, psi=ph.psi, phase=ph.kind, wall_time=wall,
        face_yaw=face, keys=keys, extra_events=extra, stick=(0.0, 0.0),
    ).cells()  # fmt: skip


def test_rows_have_the_spec_columns_and_empty_robot_state_outside_trials() -> None:
    plan = plan_for("RW")
    fam = make_phase(SETTINGS, plan.phases[FAM])
    r = dict(zip(SERVER_SAMPLE_COLUMNS, sample_row("F", fam, fam.run.step(START), 1.0, 0.0, "W", [])))
    assert r["condition"] == "" and r["psi"] is None and r["rx"] is None and r["r_c"] is None
    assert r["event"] == "task_start" and r["keys"] == "W" and r["t"] == 0.0 and r["trial"] == 0
    tr = make_phase(SETTINGS, plan.phases[trial(1)])
    r = dict(zip(SERVER_SAMPLE_COLUMNS, sample_row("F", tr, tr.run.step(START), 1.0, 0.0, "", ["focus_lost"])))
    assert r["condition"] == "RW" and r["psi"] is None and abs(r["rx"]) <= 0.05
    assert r["event"] == "task_start;focus_lost" and r["trial"] == 1
    assert np.isfinite([r["target_x"], r["target_y"]]).all()


def test_a_restored_phase_continues_its_task_from_the_last_row() -> None:
    plan = plan_for("psi=0.01")
    state = make_phase(SETTINGS, plan.phases[trial(1)])
    restore_phase(state, LastSample(task=3, tick=417, px=1.0, py=2.0, p_yaw=0.5, events=()))
    rec = state.run.step(Pose(1.0, 2.0, 0.5))
    row = dict(zip(SERVER_SAMPLE_COLUMNS, sample_row("C", state, rec, 0.0, 0.5, "", ["resumed"])))
    assert (row["task"], row["tick"], row["event"]) == (3, 418, "resumed")  # no second task_start
    assert math.hypot(row["rx"], row["ry"]) <= 0.8 * 0.05 + 1e-9  # robot from home
    done = make_phase(SETTINGS, plan.phases[trial(1)])
    restore_phase(done, LastSample(task=3, tick=417, px=1.0, py=2.0, p_yaw=0.5, events=("reached",)))
    assert done.run.task_index == 3  # the reached task is over: the next one starts
    rec2 = done.run.step(Pose(1.0, 2.0, 0.5))
    assert "task_start" in rec2.events and rec2.task == 4


def test_the_random_walkers_draws_after_a_crash_are_fresh_but_reproducible() -> None:
    plan = plan_for("RW")

    def path(resumes: int) -> list[tuple[float, float]]:
        st = make_phase(SETTINGS, plan.phases[trial(1)], resumes=resumes)
        return [(r.robot.x, r.robot.y) for r in (st.run.step(START) for _ in range(40))]  # type: ignore[union-attr]

    assert path(0) == path(0) and path(1) == path(1)
    assert path(0) != path(1)
