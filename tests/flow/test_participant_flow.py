"""The participant's flow as a state machine: every move, every illegal one, without a server.

A move returns a Transition (progress before and after, operations for the store) and
changes nothing until it is accepted; the tick returns the row to log.
"""

from __future__ import annotations

import math

import pytest

from app.flow import (
    END,
    EndPhase,
    IllegalMove,
    Lifecycle,
    Move,
    PhaseStatus,
    ResumePhase,
    SessionStatus,
    StartPhase,
    StepKind,
    SubmitQuestionnaire,
)
from app.flow.avatar import Change
from app.flow.ops import SetLifecycle
from experiments.data.records import StoredRow
from experiments.data.schema import SERVER_SAMPLE_COLUMNS
from flows import FAM, PRACTICE, SETTINGS, Clock, finish_phase, fresh, questionnaire, start, trial

ANSWERS = {"safety": "5", "comments": "fine"}


def _row(row: StoredRow) -> dict:
    return dict(zip(SERVER_SAMPLE_COLUMNS, row.cells()))


def test_a_new_participant_sees_the_instructions_of_their_first_step() -> None:
    assert (fresh().step, fresh().status) == (FAM, SessionStatus.INSTRUCTIONS)
    assert fresh(skip_familiarization=True).step == PRACTICE
    f = fresh(skip_familiarization=True, skip_practice=True)
    assert f.step == trial(1) and f.phase is not None and f.phase.condition.label == "psi=0.01"  # type: ignore[union-attr]


def test_start_is_a_transition_that_changes_nothing_until_accepted() -> None:
    flow, clock = fresh(), Clock()
    before = flow.progress
    tr = flow.start(clock.wall, clock.mono)
    assert flow.progress == before and flow.status is SessionStatus.INSTRUCTIONS
    # the first phase started: the participant's lifecycle moves to started with it
    assert tr.move is Move.START and tr.ops == (StartPhase("P1", FAM, clock.wall), SetLifecycle("P1", Lifecycle.STARTED, clock.wall))
    assert tr.after.status is SessionStatus.RUNNING and tr.after.phase_status(FAM) is PhaseStatus.RUNNING
    flow.accept(tr)
    assert flow.progress == tr.after
    with pytest.raises(IllegalMove, match="stale"):
        flow.accept(tr)  # the same transition twice


def test_each_tick_is_one_row_and_the_keys_move_the_avatar() -> None:
    flow, clock = fresh(skip_familiarization=True, skip_practice=True), Clock()
    start(flow, clock)
    flow.key_change("W", clock.mono)
    rows = [_row(flow.tick(*clock.tick()).row) for _ in range(20)]
    assert [r["tick"] for r in rows] == list(range(20))
    assert rows[0]["event"] == "task_start" and all(r["event"] == "" for r in rows[1:])
    assert all(r["keys"] == "W" for r in rows) and all(r["phase"] == "trial" and r["trial"] == 1 for r in rows)
    assert rows[-1]["px"] - rows[0]["px"] == pytest.approx(19 * 1.2 * 0.05, abs=1e-6)
    assert rows[-1]["r_c"] is not None and rows[-1]["condition"] == "psi=0.01"


def test_the_phases_last_task_ends_it_and_the_next_step_is_entered() -> None:
    flow, clock = fresh(), Clock()
    rows, tr = finish_phase(flow, clock)
    n = len(flow.plan.phases[FAM].targets)
    assert len(rows) == n and all("skipped" in _row(r)["event"] for r in rows)
    assert tr.move is Move.FINISH and tr.ops == (EndPhase("P1", FAM, PhaseStatus.DONE, clock.wall, PRACTICE),)
    assert (flow.step, flow.status) == (PRACTICE, SessionStatus.INSTRUCTIONS)
    assert flow.progress.phase_status(FAM) is PhaseStatus.DONE
    assert flow.phase is not None and flow.phase.run.tick == 0 and list(flow.phase.run.targets) == list(flow.plan.phases[PRACTICE].targets)


def test_the_whole_protocol_in_order_and_the_operations_it_asks_for() -> None:
    flow, clock = fresh("psi=0.005,RW"), Clock()
    ops = []
    for _ in range(50):  # 2 trials: 6 steps; a flow that never reaches the end fails fast
        if flow.step == END:
            break
        if flow.step.kind is StepKind.QUESTIONNAIRE:
            tr = flow.submit_questionnaire(flow.step.trial, ANSWERS, clock.wall)
            flow.accept(tr)
            ops += tr.ops
        else:
            ops += flow.start(clock.wall, clock.mono).ops  # the same move that finish_phase accepts
            _, tr = finish_phase(flow, clock)
            ops += tr.ops
    kinds = [(type(op).__name__, op.step.key if hasattr(op, "step") else str(op.to)) for op in ops]
    assert kinds == [
        ("StartPhase", "familiarization"), ("SetLifecycle", "started"), ("EndPhase", "familiarization"),
        ("StartPhase", "practice"), ("EndPhase", "practice"),
        ("StartPhase", "trial:1"), ("EndPhase", "trial:1"), ("SubmitQuestionnaire", "questionnaire:1"),
        ("StartPhase", "trial:2"), ("EndPhase", "trial:2"), ("SubmitQuestionnaire", "questionnaire:2"),
        ("SetLifecycle", "completed"),
    ]  # fmt: skip
    assert flow.lifecycle is Lifecycle.COMPLETED
    q2 = ops[-2]
    assert isinstance(q2, SubmitQuestionnaire) and q2.condition == "RW" and q2.next_step == END and q2.answers == tuple(ANSWERS.items())
    assert flow.status is SessionStatus.END and flow.phase is None
    with pytest.raises(IllegalMove):
        flow.start(clock.wall, clock.mono)  # a start after the end


def test_a_pause_is_logged_on_the_next_tick_and_continue_resumes_it() -> None:
    flow, clock = fresh(skip_familiarization=True, skip_practice=True), Clock()
    start(flow, clock)
    flow.key_change("W", clock.mono)
    for _ in range(5):
        flow.tick(*clock.tick())
    assert flow.request_pause()
    res = flow.tick(*clock.tick())
    assert _row(res.row)["event"] == "paused" and _row(res.row)["tick"] == 5
    assert res.transition is not None and res.transition.move is Move.PAUSE and res.transition.ops == ()
    flow.accept(res.transition)
    assert flow.status is SessionStatus.PAUSED and flow.keys.current().keys == ""  # held keys do not survive a pause
    with pytest.raises(IllegalMove):
        flow.tick(*clock.tick())
    x_paused = flow.pose.x
    tr = flow.start(clock.wall, clock.mono)
    assert tr.move is Move.RESUME and tr.ops == (ResumePhase("P1", trial(1)),)
    flow.accept(tr)
    r = _row(flow.tick(*clock.tick()).row)
    assert r["event"] == "resumed" and r["tick"] == 6 and r["px"] == x_paused and r["keys"] == ""
    assert math.hypot(r["rx"], r["ry"]) <= 0.8 * 0.05 + 1e-9  # the robot back at home
    assert not fresh().request_pause()  # nothing to pause before the start


def test_focus_changes_are_logged_and_release_the_keys() -> None:
    flow, clock = fresh(), Clock()
    start(flow, clock)
    flow.key_change("W", clock.mono)
    flow.focus(False, clock.mono)
    r = _row(flow.tick(*clock.tick()).row)
    assert "focus_lost" in r["event"] and flow.keys.current().keys == ""
    flow.focus(True, clock.mono)
    assert "focus_gained" in _row(flow.tick(*clock.tick()).row)["event"]


@pytest.mark.parametrize("skips", [dict(), dict(skip_familiarization=True), dict(skip_familiarization=True, skip_practice=True)])
def test_skip_in_every_phase(skips: dict) -> None:
    flow, clock = fresh(**skips), Clock()
    assert not flow.skip_task()  # not before the phase starts
    start(flow, clock)
    flow.tick(*clock.tick())
    assert flow.skip_task()
    r = _row(flow.tick(*clock.tick()).row)
    assert "skipped" in r["event"] and r["task"] == 1 and flow.phase.run.task_index == 1  # type: ignore[union-attr]
    flow.request_pause()
    flow.accept(flow.tick(*clock.tick()).transition)  # type: ignore[arg-type]
    assert flow.skip_task()  # while paused: it ends at the first tick after Continue
    flow.accept(flow.start(clock.wall, clock.mono))
    r = _row(flow.tick(*clock.tick()).row)
    assert r["event"] == "resumed;skipped" and r["task"] == 2


@pytest.mark.parametrize("where", ["instructions", "running", "paused"])
@pytest.mark.parametrize("step", [FAM, PRACTICE, trial(1)])
def test_abort_in_every_phase_and_every_status(step, where: str) -> None:
    skips = {FAM: {}, PRACTICE: dict(skip_familiarization=True), trial(1): dict(skip_familiarization=True, skip_practice=True)}[step]
    flow, clock = fresh(**skips), Clock()
    if where != "instructions":
        start(flow, clock)
        flow.tick(*clock.tick())
    if where == "paused":
        flow.request_pause()
        flow.accept(flow.tick(*clock.tick()).transition)  # type: ignore[arg-type]
    tr = flow.abort(clock.wall)
    nxt = {FAM: PRACTICE, PRACTICE: trial(1), trial(1): questionnaire(1)}[step]
    assert tr.move is Move.ABORT and tr.ops == (EndPhase("P1", step, PhaseStatus.ABORTED, clock.wall, nxt),)
    flow.accept(tr)
    assert flow.step == nxt and flow.progress.phase_status(step) is PhaseStatus.ABORTED
    if nxt.kind is StepKind.QUESTIONNAIRE:
        assert flow.status is SessionStatus.QUESTIONNAIRE
        with pytest.raises(IllegalMove):
            flow.abort(clock.wall)  # nothing to abort in a questionnaire


def test_a_questionnaire_is_submitted_once_and_only_when_due() -> None:
    flow, clock = fresh("psi=0.01,RW", skip_familiarization=True, skip_practice=True), Clock()
    assert flow.questionnaire_state(1) == "not due"
    with pytest.raises(IllegalMove, match="not due"):
        flow.submit_questionnaire(1, ANSWERS, clock.wall)
    finish_phase(flow, clock)
    assert flow.questionnaire_state(1) == "due" and flow.questionnaire_state(2) == "not due"
    with pytest.raises(IllegalMove):
        flow.submit_questionnaire(2, ANSWERS, clock.wall)
    tr = flow.submit_questionnaire(1, ANSWERS, clock.wall)
    assert tr.ops == (SubmitQuestionnaire("P1", questionnaire(1), "psi=0.01", tuple(ANSWERS.items()), clock.wall, trial(2)),)
    flow.accept(tr)
    assert flow.questionnaire_state(1) == "done" and flow.step == trial(2)
    with pytest.raises(IllegalMove, match="already submitted"):
        flow.submit_questionnaire(1, ANSWERS, clock.wall)  # a questionnaire twice
    assert flow.questionnaire_state(7) == "not due"


def test_moves_that_the_protocol_forbids_change_nothing() -> None:
    flow, clock = fresh(skip_familiarization=True, skip_practice=True), Clock()
    with pytest.raises(IllegalMove):
        flow.tick(*clock.tick())  # no tick before the start
    with pytest.raises(IllegalMove):
        flow.halt()
    start(flow, clock)
    before = flow.progress
    with pytest.raises(IllegalMove):
        flow.start(clock.wall, clock.mono)  # already running
    assert flow.progress == before
    # Two moves computed from the same state: only the first accepted one applies.
    abort, halt = flow.abort(clock.wall), flow.halt()
    flow.accept(abort)
    with pytest.raises(IllegalMove, match="stale"):
        flow.accept(halt)
    assert flow.step == questionnaire(1)
    # A finished phase never runs again: its status only goes forward.
    assert flow.progress.phase_status(trial(1)) is PhaseStatus.ABORTED
    with pytest.raises(IllegalMove):
        flow.start(clock.wall, clock.mono)


def test_a_failed_tick_loop_pauses_without_a_row_or_an_operation() -> None:
    flow, clock = fresh(), Clock()
    start(flow, clock)
    tr = flow.halt()
    assert tr.move is Move.HALT and tr.ops == ()
    flow.accept(tr)
    assert flow.status is SessionStatus.PAUSED and flow.start(clock.wall, clock.mono).move is Move.RESUME


def test_the_view_shows_the_robot_at_home_and_no_target_before_the_start() -> None:
    flow, clock = fresh(skip_familiarization=True), Clock()
    view = flow.scene(clock.mono)
    home = SETTINGS.field.home
    assert view.target is None and view.robot is not None and (view.robot.x, view.robot.y) == home
    assert abs(view.robot.yaw - math.pi) < 1e-9  # facing the participant at the start (x < 0)
    start(flow, clock)
    flow.key_change("W", clock.mono)
    assert flow.scene(clock.mono).target == flow.phase.run.target  # type: ignore[union-attr]
    assert flow.view_pose(clock.mono + 0.5).x == pytest.approx(flow.pose.x + 0.6)  # integrated to the frame time
    assert flow.pose == flow.view_pose(None)


def _inbox_walk(via_inbox: bool) -> list[dict]:
    """Keys W, then W+A, then focus lost, each between two ticks: handed to the flow at once, or
    left in its inbox as the page's socket leaves them."""
    flow, clock = fresh(skip_familiarization=True, skip_practice=True), Clock()
    start(flow, clock)
    rows = []
    for k in range(12):
        t = clock.mono + 0.02  # inside the coming tick
        if k in (1, 4, 8):
            keys = "WA" if k == 4 else "W"
            if via_inbox:
                flow.keys.inbox.append(Change(t, k, keys))
            else:
                flow.key_change(keys, t, k)
        if k == 8:
            flow.focus(False, t + 0.001)  # after the change before it, whichever way that came
        rows.append(_row(flow.tick(*clock.tick()).row))
    return rows


def test_changes_left_in_the_inbox_are_applied_by_the_tick_in_their_order() -> None:
    queued, direct = _inbox_walk(True), _inbox_walk(False)
    assert queued == direct
    assert [r["keys"] for r in queued[1:4]] == ["W"] * 3 and queued[5]["keys"] == "WA"
    assert "focus_lost" in queued[8]["event"] and queued[10]["keys"] == ""  # the focus loss let go of what came before it
    assert queued[7]["px"] > queued[0]["px"]


def test_the_ticks_view_is_the_scene_after_it() -> None:
    flow, clock = fresh(skip_familiarization=True, skip_practice=True), Clock()
    start(flow, clock)
    flow.key_change("W", clock.mono)
    for k in range(200):  # walking, then each task skipped, to the phase's end
        if k >= 5:
            flow.skip_task()
        res = flow.tick(*clock.tick())
        assert res.view == flow.scene(None)
        if res.transition is not None:
            break
    assert res.transition is not None and res.view.target is None  # the last task ended: no target
