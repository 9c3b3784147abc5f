"""Restart after a crash, at every step: the flow rebuilt from what the store holds.

The store's snapshot is built by hand here (tests/support/flows.py); tests/store checks
that a real store hands back what the flow left in it.
"""

from __future__ import annotations

import pytest

from app.flow import END, Advance, EndPhase, ParticipantFlow, PhaseStatus, SessionStatus, Step, StepKind
from app.schemas import LastSample
from flows import FAM, PRACTICE, SETTINGS, Clock, plan_for, questionnaire, snapshot, trial

STEPS = plan_for().steps  # familiarization, practice, trial 1, questionnaire 1, trial 2, questionnaire 2, end


def _before(step: Step) -> dict[Step, str]:
    """Every phase before `step` done, as the store holds it when the participant got there."""
    out = {}
    for s in STEPS[: STEPS.index(step)]:
        if s.is_phase:
            out[s] = "done"
    return out


def _restore(**kw: object) -> tuple[ParticipantFlow, tuple]:
    return ParticipantFlow.restore(snapshot(**kw), SETTINGS, 5.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("step", STEPS, ids=lambda s: s.key)
def test_restart_at_every_step_before_its_phase_began(step: Step) -> None:
    flow, ops = _restore(step=step, statuses=_before(step))
    assert ops == () and flow.step == step
    expected = {StepKind.QUESTIONNAIRE: SessionStatus.QUESTIONNAIRE, StepKind.END: SessionStatus.END}.get(
        step.kind, SessionStatus.INSTRUCTIONS
    )
    assert flow.status is expected and (flow.phase is not None) == step.is_phase


@pytest.mark.parametrize("step", [s for s in STEPS if s.is_phase], ids=lambda s: s.key)
def test_restart_in_a_running_phase_continues_it_like_a_pause(step: Step) -> None:
    last = LastSample(task=2, tick=57, px=-3.0, py=1.0, p_yaw=0.3, events=())
    flow, ops = _restore(step=step, statuses={**_before(step), step: "running"}, last={step: last}, resumes={step: 2})
    assert ops == () and (flow.step, flow.status) == (step, SessionStatus.PAUSED)
    run = flow.phase.run  # type: ignore[union-attr]
    assert (run.task_index, run.tick) == (1, 58) and (flow.pose.x, flow.pose.y, flow.pose.yaw) == (-3.0, 1.0, 0.3)
    clock = Clock()
    tr = flow.start(clock.wall, clock.mono)
    flow.accept(tr)
    row = flow.tick(*clock.tick()).row.sample
    assert (row.tick, row.event) == (58, "resumed")  # no second task_start


@pytest.mark.parametrize("step", [s for s in STEPS if s.is_phase], ids=lambda s: s.key)
def test_restart_in_a_running_phase_without_a_row_starts_its_first_task(step: Step) -> None:
    flow, ops = _restore(step=step, statuses={**_before(step), step: "running"})
    assert ops == () and flow.status is SessionStatus.PAUSED and flow.phase.run.tick == 0  # type: ignore[union-attr]


@pytest.mark.parametrize("step", [s for s in STEPS if s.is_phase], ids=lambda s: s.key)
def test_restart_after_the_last_task_ends_the_phase_whose_end_was_lost(step: Step) -> None:
    n = len(plan_for().phases[step].targets)
    last = LastSample(task=n, tick=300, px=0.0, py=0.0, p_yaw=0.0, events=("reached",))
    flow, ops = _restore(step=step, statuses={**_before(step), step: "running"}, last={step: last})
    nxt = STEPS[STEPS.index(step) + 1]
    assert ops == (EndPhase("P1", step, PhaseStatus.DONE, 5.0, nxt),)
    assert flow.step == nxt and flow.progress.phase_status(step) is PhaseStatus.DONE


@pytest.mark.parametrize("status", ["done", "aborted"])
def test_a_step_that_points_at_a_finished_phase_moves_on(status: str) -> None:
    flow, ops = _restore(step=PRACTICE, statuses={FAM: "done", PRACTICE: status})
    assert ops == (Advance("P1", PRACTICE, trial(1), 5.0),) and flow.step == trial(1)
    flow, ops = _restore(step=trial(2), statuses={**_before(trial(2)), trial(2): status})
    assert ops == (Advance("P1", trial(2), questionnaire(2), 5.0),) and flow.status is SessionStatus.QUESTIONNAIRE


def test_a_step_without_a_stored_phase_is_passed_with_an_error_in_the_log(caplog: pytest.LogCaptureFixture) -> None:
    flow, ops = _restore(step=FAM, missing=(FAM, PRACTICE))
    assert ops == (Advance("P1", FAM, trial(1), 5.0),) and flow.step == trial(1)
    assert "no stored phase" in caplog.text


def test_restart_at_the_end_stays_at_the_end() -> None:
    flow, ops = _restore(step=END, statuses=_before(END))
    assert ops == () and flow.status is SessionStatus.END and flow.questionnaire_state(2) == "done"
