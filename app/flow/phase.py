"""One phase under way: model/'s PhaseRun with its robot, and what its rows say of it."""

from __future__ import annotations

from dataclasses import dataclass, field as dc_field

import numpy as np

from app.flow.plan import PhasePlan
from app.flow.steps import StepKind
from app.schemas import LastSample
from app.settings import RobotSettings, Settings
from model.condition import Condition
from model.geometry import Pose
from model.protocol import robot_seed
from model.robots import RobotConfig, StillConfig, make_robot
from model.trial import PhaseRun


@dataclass
class PhaseState:
    """A running (or paused) phase."""

    plan: PhasePlan
    run: PhaseRun
    resume_pending: bool = False  # the next row carries `resumed`
    # What every row of the phase logs of it (docs/DATA.md), read once here, not each tick.
    trial: int = dc_field(init=False)
    kind: str = dc_field(init=False)
    label: str = dc_field(init=False)  # the condition's ("" outside a trial)
    psi: float | None = dc_field(init=False)

    def __post_init__(self) -> None:
        cond = self.plan.condition
        self.trial, self.kind = self.plan.step.trial, str(self.plan.step.kind)
        self.label = cond.label if cond is not None else ""
        self.psi = cond.psi if cond is not None else None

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
