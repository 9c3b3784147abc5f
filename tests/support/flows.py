"""Participants for the flow's own tests, built without a store or a server.

`snapshot` stands for what the store reads of a participant: their record, their plan's
phases with a status each, and a running phase's last committed row.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from app.flow import ParticipantFlow, Plan, Step, StepKind, Transition, make_plan
from app.schemas import Condition, LastSample, ParticipantRecord, ParticipantSnapshot, PhaseRecord, StudyConfig
from app.settings import Settings
from experiments.data.records import StoredRow
from model.params import DT

SETTINGS = Settings(familiarization_walks=2, practice_walks=2)
FAM, PRACTICE = Step(StepKind.FAMILIARIZATION), Step(StepKind.PRACTICE)


def trial(n: int) -> Step:
    return Step(StepKind.TRIAL, n)


def questionnaire(n: int) -> Step:
    return Step(StepKind.QUESTIONNAIRE, n)


def plan_for(conditions: str = "psi=0.01,RW", *, skip_familiarization: bool = False, skip_practice: bool = False, seed: int = 7,
             consent: bool = False, preflight: bool = False) -> Plan:  # fmt: skip
    conds = [Condition.parse(c) for c in conditions.split(",")]
    return make_plan(seed, conds, skip_familiarization=skip_familiarization, skip_practice=skip_practice, settings=SETTINGS,
                     consent=consent, preflight=preflight)  # fmt: skip


def snapshot(
    conditions: str = "psi=0.01,RW",
    *,
    skip_familiarization: bool = False,
    skip_practice: bool = False,
    seed: int = 7,
    step: Step | None = None,
    statuses: Mapping[Step, str] | None = None,
    last: Mapping[Step, LastSample] | None = None,
    resumes: Mapping[Step, int] | None = None,
    missing: tuple[Step, ...] = (),
    consent: bool = False,
    preflight: bool = False,
    lifecycle: str = "invited",
    study: StudyConfig | None = None,
) -> ParticipantSnapshot:
    plan = plan_for(
        conditions, skip_familiarization=skip_familiarization, skip_practice=skip_practice, seed=seed, consent=consent, preflight=preflight
    )
    statuses, last, resumes = statuses or {}, last or {}, resumes or {}
    record = ParticipantRecord(
        id="P1", token="t" * 32, external_id=None, age=None, gender=None, note="", created_at=0.0, seed=seed,
        conditions=[Condition.parse(c) for c in conditions.split(",")], rotation_index=None,
        skip_familiarization=skip_familiarization, skip_practice=skip_practice, status="", step=(step or plan.steps[0]).key,
        consent=consent, preflight=preflight, lifecycle=lifecycle,
    )  # fmt: skip
    phases = [
        PhaseRecord(
            participant_id="P1",
            phase=str(p.step.kind),
            trial=p.step.trial,
            condition=p.condition,
            seed=p.seed,
            targets=list(p.targets),
            status=statuses.get(p.step, "pending"),
            started_at=None,
            ended_at=None,  # type: ignore[arg-type]
            resumes=resumes.get(p.step, 0),
            last_sample=last.get(p.step),
        )
        for p in plan.phases.values()
        if p.step not in missing
    ]
    return ParticipantSnapshot(record=record, phases=phases, study=study or StudyConfig.default_study())


def fresh(conditions: str = "psi=0.01,RW", **kw: object) -> ParticipantFlow:
    flow, ops = ParticipantFlow.restore(snapshot(conditions, **kw), SETTINGS, 0.0)  # type: ignore[arg-type]
    assert ops == ()
    return flow


@dataclass
class Clock:
    """The live side's two clocks, stepped by hand: monotonic (ticks, keys) and wall (rows, ops)."""

    mono: float = 100.0
    wall: float = 1_700_000_000.0

    def tick(self) -> tuple[float, float]:
        self.mono += DT
        self.wall += DT
        return self.mono, self.wall


def start(flow: ParticipantFlow, clock: Clock) -> Transition:
    tr = flow.start(clock.wall, clock.mono)
    flow.accept(tr)
    return tr


def finish_phase(flow: ParticipantFlow, clock: Clock) -> tuple[list[StoredRow], Transition]:
    """Start the current phase and skip every task: its rows and the transition that ended it."""
    start(flow, clock)
    rows = []
    for _ in range(1000):  # a phase has at most a few dozen tasks: a skip that never ends one fails fast
        assert flow.skip_task()
        res = flow.tick(*clock.tick())
        rows.append(res.row)
        if res.transition is not None:
            flow.accept(res.transition)
            return rows, res.transition
    raise AssertionError("skipping 1000 tasks did not end the phase")
