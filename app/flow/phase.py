"""One phase under way: model/'s PhaseRun with its robot, and the log rows it produces."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.flow.avatar import NOTHING, Held
from app.flow.plan import PhasePlan
from app.flow.steps import StepKind
from app.schemas import LastSample
from app.settings import RobotSettings, Settings
from experiments.data import records
from experiments.data.schema import SAMPLE_COLUMNS, SAMPLE_LIVE_COLUMNS
from model.condition import Condition
from model.geometry import Pose
from model.protocol import robot_seed
from model.robots import RobotConfig, StillConfig, make_robot
from model.trial import PhaseRun, TickRecord


@dataclass
class PhaseState:
    """A running (or paused) phase."""

    plan: PhasePlan
    run: PhaseRun
    resume_pending: bool = False  # the next row carries `resumed`

    @property
    def condition(self) -> Condition | None:
        return self.plan.condition


def robot_for(condition: Condition, robot: RobotSettings) -> RobotConfig:
    """The configured robot of a trial's condition: its kind's config, the rest from the settings."""
    kind = condition.robot
    return kind.configure(condition, kind.options(dict(robot)))


def make_phase(settings: Settings, plan: PhasePlan, resumes: int = 0) -> PhaseState:
    """A fresh PhaseRun for a planned phase, with its robot (none, the practice's still robot, or the trial's).

    The random walker's draws come from the phase's seed and the number of resumes, so a
    trial continued after a crash does not replay the draws it made before it.
    """
    field = settings.field
    robot = None
    if plan.step.kind is StepKind.PRACTICE:
        robot = make_robot(StillConfig(), field, np.random.default_rng(0))
    elif plan.step.kind is StepKind.TRIAL:
        assert plan.condition is not None
        rng = np.random.default_rng(robot_seed(plan.seed, plan.step.trial, restarts=resumes))
        robot = make_robot(robot_for(plan.condition, settings.robot), field, rng)
    run = PhaseRun(list(plan.targets), field, robot, Pose(*field.start))
    return PhaseState(plan=plan, run=run)


def restore_phase(state: PhaseState, last: LastSample | None) -> None:
    """After a server restart: continue at the last committed row (pause semantics, docs/PROTOCOL.md)."""
    if last is None:
        return
    finished = bool({"reached", "skipped"} & set(last.events))
    state.run.resume_at(
        task_index=last.task - (0 if finished else 1),
        tick=last.tick + 1,
        participant=Pose(last.px, last.py, last.p_yaw),
        mid_task=not finished,
    )


def sample_row(
    participant_id: str,
    phase: PhaseState,
    rec: TickRecord,
    wall_time: float,
    face_world: float,
    keys: str,
    extra_events: list[str],
    stick: Held = NOTHING,
) -> tuple[Any, ...]:
    """One stored samples row (docs/DATA.md): the core columns built by the export's own row
    builder, the stick, and empty cells for what the page drew (`with_drawn` fills them)."""
    cond = phase.condition
    step = phase.plan.step
    row = records.sample_row(
        rec,
        participant_id=participant_id,
        trial=step.trial,
        condition=cond.label if cond is not None else "",
        psi=cond.psi if cond is not None else None,
        phase=str(step.kind),
        wall_time=wall_time,
        face_yaw=face_world,
        keys=keys,
        extra_events=extra_events,
    )
    return (*records.sample_values(row), stick.fwd, stick.turn, *DRAWN_EMPTY)


#: Where the page's report goes in a stored row (STORED_SAMPLE_COLUMNS' order).
DRAWN_COLUMNS = SAMPLE_LIVE_COLUMNS[2:]
DRAWN_START = len(SAMPLE_COLUMNS) + 2
DRAWN_EMPTY: tuple[None, ...] = (None,) * len(DRAWN_COLUMNS)


def with_drawn(row: tuple[Any, ...], drawn: Sequence[float | None]) -> tuple[Any, ...]:
    """The row with the page's report of what it drew at the row's time (DRAWN_COLUMNS' order)."""
    assert len(drawn) == len(DRAWN_COLUMNS)
    return (*row[:DRAWN_START], *drawn)
