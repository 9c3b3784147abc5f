"""One participant's flow through the protocol, as a pure state machine.

`ParticipantFlow` holds where the participant is (`progress`: step, status, the statuses
of their phases) and the phase under way (model/'s `PhaseRun`). Its moves never do I/O:

* input (`key_change`, `set_face`, `focus`, `request_pause`, `skip_task`, and the changes
  the page's socket leaves in `keys.inbox`) only changes memory and is never refused;
* a protocol move (`start`, `abort`, `halt`, `submit_questionnaire`, and the phase end or
  pause that a `tick` finds) returns a `Transition`: the progress before and after and the
  operations the store must persist. Nothing changes until `accept(transition)`, so the
  live side may apply it at once or only once the store has committed its operations;
* `tick` advances the phase one 50 ms period and returns the row to log.

A move that the protocol forbids (a start after the end, a questionnaire twice, a stale
transition, a status going backwards) raises `IllegalMove` and changes nothing.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field as dc_field, replace
from enum import StrEnum
from types import MappingProxyType
from typing import Literal

from app.flow import ops
from app.flow.avatar import NOTHING, KeyInput, integrate
from app.flow.phase import PhaseState, make_phase, restore_phase
from app.flow.plan import Plan, phase_step, plan_of
from app.flow.steps import END, Lifecycle, PhaseStatus, SessionStatus, Step, StepKind, entry_status, next_step
from app.schemas import LastSample, ParticipantRecord, ParticipantSnapshot, PreflightResult, StudyConfig
from app.settings import Settings
from experiments.data import records
from model.geometry import Pose, facing
from model.trial import TickRecord

log = logging.getLogger(__name__)


class IllegalMove(ValueError):
    """A move the protocol does not allow from the current state; nothing was changed."""


class Move(StrEnum):
    START = "start"
    RESUME = "resume"
    FINISH = "finish"  # the last task of the phase was reached or skipped
    ABORT = "abort"
    PAUSE = "pause"  # the tick that noticed a closed page
    HALT = "halt"  # the tick loop failed: paused without a row
    QUESTIONNAIRE = "questionnaire"
    ADVANCE = "advance"  # past a phase found finished or missing on load
    CONSENT = "consent"  # accepted or declined
    PREFLIGHT = "preflight"  # passed or screened out


def preflight_failures(result: PreflightResult, study: StudyConfig) -> list[str]:
    """Which of the study's requirements the page's measurements miss: webgl, window, keyboard, fps."""
    out = []
    if not result.webgl:
        out.append("webgl")
    if result.width < study.min_width or result.height < study.min_height:
        out.append("window")
    if not result.keyboard:
        out.append("keyboard")
    if result.fps < study.min_fps:
        out.append("fps")
    return out


@dataclass(frozen=True)
class Progress:
    step: Step
    status: SessionStatus
    phases: Mapping[Step, PhaseStatus]
    lifecycle: Lifecycle = Lifecycle.INVITED

    def phase_status(self, step: Step | None = None) -> PhaseStatus | None:
        return self.phases.get(self.step if step is None else step)


@dataclass(frozen=True)
class Transition:
    move: Move
    before: Progress
    after: Progress
    ops: tuple[ops.Op, ...] = ()
    at: float = 0.0  # server monotonic time of the move (key bookkeeping)


@dataclass(frozen=True)
class TickResult:
    row: records.StoredRow  # the samples row (docs/DATA.md)
    record: TickRecord
    task_ended: bool
    transition: Transition | None  # FINISH or PAUSE, to be accepted
    events: frozenset[str] = frozenset()  # the row's events (the model's and the flow's), not re-read from its cell
    view: SceneView | None = None  # what the page is to draw after it (`ParticipantFlow.scene`)
    in_trial: bool = False


@dataclass(frozen=True)
class SceneView:
    """What the participant's 3D view shows now."""

    pose: Pose
    face_offset: float
    robot: Pose | None
    target: str | None
    running: bool = False
    ack: int = 0  # the page's last input change integrated into `pose` (`KeyInput.acked`)


QuestionnaireState = Literal["due", "done", "not due"]


@dataclass
class ParticipantFlow:
    record: ParticipantRecord
    plan: Plan
    progress: Progress
    settings: Settings
    study: StudyConfig = dc_field(default_factory=StudyConfig.default_study)
    phase: PhaseState | None = None
    pose: Pose = Pose(0.0, 0.0, 0.0)
    face_offset: float = 0.0
    keys: KeyInput = dc_field(default_factory=KeyInput)
    pending_events: list[str] = dc_field(default_factory=list)
    pause_requested: bool = False
    preflight_tries: int = 0  # preflight checks reported so far
    preflight_failed: tuple[str, ...] = ()  # what the last one missed, while a retry is due
    preflight_fps: float = 0.0  # ... and the frame rate it measured
    bumping: bool = False  # the last tick ended against an obstacle (a new contact logs `bumped`)

    def __post_init__(self) -> None:
        self.keys.rewind_window = self.settings.input_rewind

    # --- building ------------------------------------------------------------------------

    @classmethod
    def restore(cls, snapshot: ParticipantSnapshot, settings: Settings, wall: float) -> tuple[ParticipantFlow, tuple[ops.Op, ...]]:
        """The flow of a participant as stored, and the operations that bring the store in line.

        Used on every load, so also after a crash: a phase that was running continues like
        a pause from its last committed row; a phase found finished (or missing) is passed.
        """
        rec = snapshot.record
        plan = plan_of(rec, snapshot.phases)
        statuses = {phase_step(ph): PhaseStatus(ph.status) for ph in snapshot.phases}
        last = {phase_step(ph): ph.last_sample for ph in snapshot.phases}
        resumes = {phase_step(ph): ph.resumes for ph in snapshot.phases}
        step = Step.parse(rec.step)
        if step not in plan.steps:
            raise ValueError(f"participant {rec.id}: stored step {step} is not in their protocol")
        out: list[ops.Op] = []
        if step.is_phase and (step not in statuses or statuses[step].finished):
            if step not in statuses:
                log.error("participant %s: no stored phase for step %s", rec.id, step)
            nxt = next_step(plan.steps, statuses, step)
            out.append(ops.Advance(rec.id, step, nxt, wall))
            step = nxt
        progress = Progress(step, entry_status(step, statuses.get(step)), MappingProxyType(statuses), Lifecycle(rec.lifecycle))
        flow = cls(rec, plan, progress, settings, snapshot.study, pose=Pose(*settings.field.start), preflight_tries=rec.preflight_attempts)
        flow._enter(resumes.get(step, 0), last.get(step))
        if flow.phase is not None and flow.phase.run.done:  # its end never reached the store
            tr = flow._finish(PhaseStatus.DONE, wall, 0.0)
            out += tr.ops
            flow.accept(tr)
        return flow, tuple(out)

    def _enter(self, resumes: int = 0, last: LastSample | None = None) -> None:
        """Set up the current step: a phase gets its PhaseRun, started where it stopped."""
        step = self.progress.step
        self.phase = None
        if not step.is_phase:
            return
        plan = self.plan.phase(step)
        assert plan is not None, f"{step} has no planned phase"
        self.phase = make_phase(self.settings, plan, resumes=resumes)
        if self.progress.phase_status() is PhaseStatus.RUNNING:
            restore_phase(self.phase, last)
        self.pose = self.phase.run.participant
        self.face_offset = 0.0

    # --- what is where ----------------------------------------------------------------------

    @property
    def pid(self) -> str:
        return self.record.id

    @property
    def step(self) -> Step:
        return self.progress.step

    @property
    def status(self) -> SessionStatus:
        return self.progress.status

    @property
    def lifecycle(self) -> Lifecycle:
        return self.progress.lifecycle

    def questionnaire_state(self, trial: int) -> QuestionnaireState:
        q = Step(StepKind.QUESTIONNAIRE, trial)
        if q == self.step:
            return "due"
        steps = self.plan.steps
        if q in steps and steps.index(self.step) > steps.index(q):
            return "done"  # only a submission leads past a questionnaire
        return "not due"

    def view_pose(self, t: float | None) -> Pose:
        """The avatar now: the last tick's pose integrated to `t` with the keys since (not logged)."""
        if t is None or self.status is not SessionStatus.RUNNING or self.phase is None:
            return self.pose
        self.keys.settle()
        pose, _ = integrate(self.pose, self.keys.held, self.keys.events, self.keys.since, t, self.settings.field, self._robot_xy())
        return pose

    def scene(self, t: float | None = None) -> SceneView:
        run = self.phase.run if self.phase is not None else None
        robot = run.robot.pose if (run is not None and run.robot is not None) else None
        shown = (SessionStatus.RUNNING, SessionStatus.PAUSED)
        target = run.target if (run is not None and not run.done and self.status in shown) else None
        if self.status is SessionStatus.INSTRUCTIONS and robot is not None:
            home = self.settings.field.home  # shown at home facing the participant, as it will start
            robot = Pose(home[0], home[1], facing(home, (self.pose.x, self.pose.y)))
        return SceneView(self.view_pose(t), self.face_offset, robot, target, self.status is SessionStatus.RUNNING, self.keys.acked)

    def _robot_xy(self) -> tuple[float, float] | None:
        robot = self.phase.run.robot if self.phase is not None else None
        return (robot.pose.x, robot.pose.y) if robot is not None else None

    # --- input -----------------------------------------------------------------------------

    def key_change(self, keys: str, t: float, seq: int = 0) -> None:
        self.keys.key_change(keys, t, seq)

    def stick_change(self, fwd: float, turn: float, t: float, seq: int = 0) -> None:
        self.keys.stick_change(fwd, turn, t, seq)

    def set_face(self, yaw: float) -> None:
        self.face_offset = yaw

    def focus(self, focused: bool, t: float) -> None:
        self.keys.settle()  # after the changes that came before it
        if not focused and self.keys.current() != NOTHING:
            self.keys.change(NOTHING, t)  # keys and stick both let go
        if self.status is SessionStatus.RUNNING:
            self.pending_events.append("focus_gained" if focused else "focus_lost")

    def request_pause(self) -> bool:
        """The page closed or lost its connection: the next tick logs `paused`."""
        if self.status is SessionStatus.RUNNING:
            self.pause_requested = True
            return True
        return False

    def skip_task(self) -> bool:
        """The experimenter skips the current task: it ends at the next tick, marked `skipped`."""
        run = self.phase.run if self.phase is not None else None
        if run is None or run.done or self.status not in (SessionStatus.RUNNING, SessionStatus.PAUSED):
            return False
        run.skip()
        return True

    def skip_periods(self, n: int) -> None:
        """Periods the loop missed: not caught up, they leave a gap in `tick`."""
        if self.phase is not None:
            self.phase.run.tick += n

    # --- protocol moves (nothing changes until `accept`) -----------------------------------

    def start(self, wall: float, mono: float) -> Transition:
        """Enter / Start / Continue on the page."""
        p = self.progress
        if self.phase is None or p.status not in (SessionStatus.INSTRUCTIONS, SessionStatus.PAUSED):
            raise IllegalMove(f"nothing to start at {p.step} ({p.status})")
        if p.lifecycle.final:
            raise IllegalMove(f"the participant is {p.lifecycle}")
        if p.status is SessionStatus.INSTRUCTIONS:
            after = self._with(p, status=SessionStatus.RUNNING, phase=PhaseStatus.RUNNING)
            out: tuple[ops.Op, ...] = (ops.StartPhase(self.pid, p.step, wall),)
            if p.lifecycle is not Lifecycle.STARTED:
                after = replace(after, lifecycle=Lifecycle.STARTED)
                out += (ops.SetLifecycle(self.pid, Lifecycle.STARTED, wall),)
            return Transition(Move.START, p, after, out, mono)
        after = replace(p, status=SessionStatus.RUNNING)
        return Transition(Move.RESUME, p, after, (ops.ResumePhase(self.pid, p.step),), mono)

    def abort(self, wall: float, mono: float = 0.0) -> Transition:
        """The experimenter aborts the current phase (a trial goes on to its questionnaire);
        one not yet begun is recorded as aborted too, so that it is not offered again."""
        if self.phase is None:
            raise IllegalMove(f"no phase to abort at {self.step}")
        return self._finish(PhaseStatus.ABORTED, wall, mono)

    def halt(self) -> Transition:
        """The tick loop failed: the phase stops as if paused, without a `paused` row."""
        if self.status is not SessionStatus.RUNNING:
            raise IllegalMove(f"not running at {self.step}")
        return Transition(Move.HALT, self.progress, replace(self.progress, status=SessionStatus.PAUSED))

    def submit_questionnaire(self, trial: int, answers: Mapping[str, str], wall: float) -> Transition:
        state = self.questionnaire_state(trial)
        if state != "due":
            raise IllegalMove(f"questionnaire {trial} is {'already submitted' if state == 'done' else 'not due'}")
        p = self.progress
        nxt = next_step(self.plan.steps, p.phases, p.step)
        after = Progress(nxt, entry_status(nxt, p.phases.get(nxt)), p.phases, p.lifecycle)
        label = self.record.conditions[trial - 1].label
        out: tuple[ops.Op, ...] = (ops.SubmitQuestionnaire(self.pid, p.step, label, tuple(answers.items()), wall, nxt),)
        return self._completing(Transition(Move.QUESTIONNAIRE, p, after, out), wall)

    def _completing(self, tr: Transition, wall: float) -> Transition:
        """A move that reaches the end after the protocol ran: the participant has completed."""
        if tr.after.step != END or tr.before.step == END or not tr.before.lifecycle.can_become(Lifecycle.COMPLETED):
            return tr
        after = replace(tr.after, lifecycle=Lifecycle.COMPLETED)
        return replace(tr, after=after, ops=tr.ops + (ops.SetLifecycle(self.pid, Lifecycle.COMPLETED, wall),))

    def consent(self, accept: bool, wall: float) -> Transition:
        """The consent page's answer: on to the preflight check, or (declined) to the end, returned."""
        p = self.progress
        if p.step.kind is not StepKind.CONSENT:
            raise IllegalMove(f"no consent is due at {p.step}")
        nxt = next_step(self.plan.steps, p.phases, p.step) if accept else END
        life = Lifecycle.CONSENTED if accept else Lifecycle.RETURNED
        after = Progress(nxt, entry_status(nxt, p.phases.get(nxt)), p.phases, life)
        out = (ops.Advance(self.pid, p.step, nxt, wall), ops.SetLifecycle(self.pid, life, wall))
        return Transition(Move.CONSENT, p, after, out)

    def preflight(self, result: PreflightResult, wall: float) -> Transition:
        """The preflight check's measurements: on to familiarization; failed, the check again
        while the study's `preflight_attempts` allow; failed the last time, screened out (to the end)."""
        p = self.progress
        if p.step.kind is not StepKind.PREFLIGHT:
            raise IllegalMove(f"no preflight check is due at {p.step}")
        failures = tuple(preflight_failures(result, self.study))
        passed = not failures
        attempt = self.preflight_tries + 1
        record = ops.RecordPreflight(self.pid, result.model_dump_json(), passed, attempt, wall, failures)
        if not passed and attempt < self.study.preflight_attempts:
            return Transition(Move.PREFLIGHT, p, p, (record,))  # the same screen again, saying why
        nxt = next_step(self.plan.steps, p.phases, p.step) if passed else END
        life = p.lifecycle if passed else Lifecycle.SCREENED_OUT
        after = Progress(nxt, entry_status(nxt, p.phases.get(nxt)), p.phases, life)
        out: tuple[ops.Op, ...] = (record, ops.Advance(self.pid, p.step, nxt, wall))
        if not passed:
            out += (ops.SetLifecycle(self.pid, life, wall),)
        return Transition(Move.PREFLIGHT, p, after, out)

    def _finish(self, status: PhaseStatus, wall: float, mono: float) -> Transition:
        p = self.progress
        after_phases = self._phases_with(p, p.step, status)
        nxt = next_step(self.plan.steps, after_phases, p.step)
        after = Progress(nxt, entry_status(nxt, after_phases.get(nxt)), after_phases, p.lifecycle)
        move = Move.FINISH if status is PhaseStatus.DONE else Move.ABORT
        tr = Transition(move, p, after, (ops.EndPhase(self.pid, p.step, status, wall, nxt),), mono)
        return self._completing(tr, wall)

    def _with(self, p: Progress, *, status: SessionStatus, phase: PhaseStatus) -> Progress:
        return Progress(p.step, status, self._phases_with(p, p.step, phase), p.lifecycle)

    @staticmethod
    def _phases_with(p: Progress, step: Step, status: PhaseStatus) -> Mapping[Step, PhaseStatus]:
        old = p.phases.get(step, PhaseStatus.PENDING)
        if old is not status and not old.can_become(status):
            raise IllegalMove(f"{step} cannot go from {old} to {status}")
        return MappingProxyType({**p.phases, step: status})

    def accept(self, tr: Transition) -> None:
        """Apply a transition: at once, or after the store has committed its operations."""
        if tr.before != self.progress:
            raise IllegalMove(f"stale {tr.move}: the flow is at {self.step} ({self.status}), not {tr.before.step}")
        self.progress = tr.after
        self.keys.settle()
        self.keys.forget_history()  # no late input is put back across a start, pause or step
        if tr.move is Move.PREFLIGHT:
            for op in tr.ops:
                if isinstance(op, ops.RecordPreflight):
                    self.preflight_tries, self.preflight_failed = op.attempt, op.failures
                    self.preflight_fps = float(PreflightResult.model_validate_json(op.result_json).fps)
        if tr.move is Move.START or tr.move is Move.RESUME:
            assert self.phase is not None
            if tr.move is Move.RESUME:
                self.phase.run.interrupt()  # robot home (docs/DATA.md); the participant stays
                self.phase.resume_pending = True
            self.pause_requested = False
            self.keys.advance(tr.at, self.keys.current())
        elif tr.move is Move.PAUSE:
            self.pause_requested = False
            self.keys.reset(tr.at)
        elif tr.move is not Move.HALT:  # the step moved on
            self.pause_requested = False
            self._enter()

    # --- the tick --------------------------------------------------------------------------

    def tick(self, t: float, wall: float) -> TickResult:
        """One 50 ms period ending at monotonic time `t`: integrate, step the phase, build the row."""
        ph = self.phase
        if ph is None or self.status is not SessionStatus.RUNNING:
            raise IllegalMove(f"no running phase at {self.step} ({self.status})")
        run = ph.run
        walked = self.keys.period(self.pose, t, self.settings.field, self._robot_xy())
        rec = run.step(walked.start, walked.strides, self.face_offset)  # walked, the robot's response, the task
        self.pose = rec.participant
        bumped = rec.bumped and not self.bumping
        self.bumping = rec.bumped
        pausing = self.pause_requested
        extra = self.pending_events
        self.pending_events = []
        if ph.resume_pending:
            extra.insert(0, "resumed")
            ph.resume_pending = False
        if walked.late:
            extra.append("late_input")
        if bumped:
            extra.append("bumped")
        if pausing:
            extra.append("paused")
        row = records.stored_row(
            rec, participant_id=self.pid, trial=ph.trial, condition=ph.label, psi=ph.psi, phase=ph.kind, wall_time=wall,
            face_yaw=rec.face_yaw, keys=walked.keys, extra_events=extra, stick=(walked.stick.fwd, walked.stick.turn),
        )  # fmt: skip
        ended = "reached" in rec.events or "skipped" in rec.events
        tr = None
        if ended and rec.next_target is None:  # the phase's last task
            tr = self._finish(PhaseStatus.DONE, wall, t)
        elif pausing:
            tr = Transition(Move.PAUSE, self.progress, replace(self.progress, status=SessionStatus.PAUSED), (), t)
        # `scene(None)` after this tick, from the step's record: the running phase's view.
        view = SceneView(self.pose, self.face_offset, rec.robot, rec.next_target, True, self.keys.acked)
        return TickResult(row, rec, ended, tr, frozenset((*rec.events, *extra)), view, ph.kind == StepKind.TRIAL)
