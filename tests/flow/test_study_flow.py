"""Consent, the preflight check and the lifecycle in the pure flow (no server, no store)."""

from __future__ import annotations

import pytest

from app.flow import END, IllegalMove, Lifecycle, SessionStatus, Step, StepKind, preflight_failures
from app.flow.ops import Advance, RecordPreflight, SetLifecycle
from app.schemas import PreflightResult, StudyConfig
from flows import FAM, Clock, finish_phase, fresh, trial

STUDY = StudyConfig(name="s", min_fps=30, min_width=800, min_height=450)
CONSENT, PREFLIGHT = Step(StepKind.CONSENT), Step(StepKind.PREFLIGHT)
GOOD = PreflightResult(webgl=True, width=1280, height=720, keyboard=True, fps=58.0, renderer="x")


def online(**kw: object):  # type: ignore[no-untyped-def]
    return fresh("RW", consent=True, preflight=True, study=STUDY, **kw)


def test_a_study_participant_begins_with_consent_then_the_preflight_check() -> None:
    flow = online()
    assert flow.plan.steps[:3] == (CONSENT, PREFLIGHT, FAM) and flow.status is SessionStatus.CONSENT
    with pytest.raises(IllegalMove):
        flow.start(0.0, 0.0)  # nothing runs before consent
    with pytest.raises(IllegalMove):
        flow.preflight(GOOD, 0.0)
    tr = flow.consent(True, 5.0)
    assert flow.step == CONSENT  # nothing changes until accepted
    assert tr.ops == (Advance("P1", CONSENT, PREFLIGHT, 5.0), SetLifecycle("P1", Lifecycle.CONSENTED, 5.0))
    flow.accept(tr)
    assert flow.status is SessionStatus.PREFLIGHT and flow.lifecycle is Lifecycle.CONSENTED
    tr = flow.preflight(GOOD, 6.0)
    assert isinstance(tr.ops[0], RecordPreflight) and tr.ops[0].passed and tr.ops[1] == Advance("P1", PREFLIGHT, FAM, 6.0)
    flow.accept(tr)
    assert flow.step == FAM and flow.status is SessionStatus.INSTRUCTIONS
    start = flow.start(7.0, 7.0)
    assert SetLifecycle("P1", Lifecycle.STARTED, 7.0) in start.ops
    with pytest.raises(IllegalMove):
        flow.consent(True, 8.0)  # consent is given once


def test_declining_consent_ends_the_study_as_returned() -> None:
    flow = online()
    flow.accept(flow.consent(False, 1.0))
    assert flow.step == END and flow.lifecycle is Lifecycle.RETURNED


@pytest.mark.parametrize(
    ("change", "failure"),
    [
        ({"webgl": False}, "webgl"),
        ({"width": 799}, "window"),
        ({"height": 300}, "window"),
        ({"keyboard": False}, "keyboard"),
        ({"fps": 29.9}, "fps"),
    ],
)
def test_each_requirement_missed_screens_out(change: dict, failure: str) -> None:
    result = GOOD.model_copy(update=change)
    assert preflight_failures(result, STUDY) == [failure]
    flow = online()
    flow.accept(flow.consent(True, 1.0))
    for attempt in range(1, STUDY.preflight_attempts):  # a retry first: the same screen, the attempt logged
        tr = flow.preflight(result, 1.0 + attempt)
        assert tr.after == tr.before and tr.ops == (
            RecordPreflight("P1", result.model_dump_json(), False, attempt, 1.0 + attempt, (failure,)),
        )
        flow.accept(tr)
        assert flow.status is SessionStatus.PREFLIGHT and flow.preflight_failed == (failure,) and flow.preflight_tries == attempt
    tr = flow.preflight(result, 9.0)  # the last one allowed
    assert tr.after.step == END and tr.after.lifecycle is Lifecycle.SCREENED_OUT
    assert SetLifecycle("P1", Lifecycle.SCREENED_OUT, 9.0) in tr.ops and not tr.ops[0].passed  # type: ignore[union-attr]
    assert tr.ops[0].attempt == STUDY.preflight_attempts  # type: ignore[union-attr]


def test_a_retry_that_passes_goes_on_and_a_single_attempt_study_screens_out_at_once() -> None:
    slow = GOOD.model_copy(update={"fps": 5.0})
    flow = online()
    flow.accept(flow.consent(True, 1.0))
    flow.accept(flow.preflight(slow, 2.0))
    tr = flow.preflight(GOOD, 3.0)
    assert tr.after.step == FAM and tr.ops[0].attempt == 2 and tr.ops[0].passed  # type: ignore[union-attr]
    once = fresh("RW", consent=True, preflight=True, study=STUDY.model_copy(update={"preflight_attempts": 1}))
    once.accept(once.consent(True, 1.0))
    assert once.preflight(slow, 2.0).after.lifecycle is Lifecycle.SCREENED_OUT


def test_a_screened_out_or_timed_out_participant_cannot_start_a_phase() -> None:
    flow = fresh("RW", lifecycle="timed_out")
    with pytest.raises(IllegalMove, match="timed_out"):
        flow.start(0.0, 0.0)


def test_the_lifecycle_only_goes_forward() -> None:
    L = Lifecycle
    assert L.INVITED.can_become(L.CONSENTED) and L.CONSENTED.can_become(L.STARTED) and L.STARTED.can_become(L.COMPLETED)
    assert not L.COMPLETED.can_become(L.STARTED) and not L.SCREENED_OUT.can_become(L.STARTED)
    assert not L.TIMED_OUT.can_become(L.COMPLETED) and not L.WITHDRAWN.can_become(L.INVITED)
    assert all(x.can_become(L.WITHDRAWN) for x in L if x is not L.WITHDRAWN)
    assert {x for x in L if x.holds_row} == {L.INVITED, L.CONSENTED, L.STARTED, L.COMPLETED}


def test_the_last_questionnaire_completes_the_participant() -> None:
    flow, clock = fresh("RW", skip_familiarization=True, skip_practice=True), Clock()
    finish_phase(flow, clock)
    tr = flow.submit_questionnaire(1, {"safety": "3"}, clock.wall)
    assert tr.after.step == END and tr.after.lifecycle is Lifecycle.COMPLETED
    assert tr.ops[-1] == SetLifecycle("P1", Lifecycle.COMPLETED, clock.wall)
    assert trial(1) in flow.plan.phases
