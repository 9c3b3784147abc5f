"""One participant's state on the server, without I/O: keys, avatar, phase, log rows.

The runtime (app/runtime.py) owns the clock and the connections and calls into this.
Times here are the server's monotonic clock in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as dc_field
from typing import Any

import numpy as np

from app.rings import Ring
from app.schemas import Condition, ParticipantRecord, PhaseRecord
from app.settings import Settings
from app.storage import derive_seed, split_step
from experiments import records
from model.field import move_avatar
from model.geometry import Pose, wrap
from model.simulation import make_robot
from model.trial import PhaseRun, TickRecord

# Longest sub-step of the avatar integration: turning and walking are applied in turn,
# so shorter sub-steps follow a curved walk more closely.
MAX_SUBSTEP = 0.025
# A key event may be stamped this much before it reached us (the page's own delay).
MAX_CLIENT_DELAY = 0.2

INSTRUCTIONS: dict[str, tuple[str, list[str]]] = {
    "familiarization": (
        "Getting used to walking",
        [
            "Walk to the pole that is red. When you reach it, another pole turns red.",
            "W or Up arrow: walk forward. S or Down arrow: walk back. A / Left and D / Right: turn.",
            "Click the view to look around with the mouse (up to 90 degrees to each side); press Esc to release the mouse.",
        ],
    ),
    "practice": (
        "Practice with the robot",
        [
            "A robot now stands in the middle of the field. In this practice it does not move.",
            "Walk to the red pole as before. You cannot walk through the robot or the poles.",
        ],
    ),
    "trial": (
        "Trial",
        [
            "Walk to whatever turns red: one of the poles, or the object the robot is holding. There are 10 targets.",
            "The robot cannot determine the target color and knows nothing about its given task.",
            "The robot is currently handing off the objects it is holding.",
        ],
    ),
}
PAUSED_LINES = [
    "The experiment was interrupted (the page was closed, reloaded or lost its connection).",
    "You continue with the same target.",
]
PAUSED_ROBOT_LINE = "The robot is back in the middle of the field."


def keys_motion(keys: str, settings: Settings) -> tuple[float, float]:
    """(forward m/s, turn rad/s) for a held-key set: opposite keys cancel."""
    f = settings.field
    fwd = (f.walk_speed if "W" in keys else 0.0) - (f.back_speed if "S" in keys else 0.0)
    if "W" in keys and "S" in keys:
        fwd = 0.0
    turn = (f.turn_speed if "A" in keys else 0.0) - (f.turn_speed if "D" in keys else 0.0)
    return fwd, turn


def integrate(
    pose: Pose,
    keys: str,
    events: list[tuple[float, str]],
    t0: float,
    t1: float,
    settings: Settings,
    robot_xy: tuple[float, float] | None,
) -> tuple[Pose, str]:
    """The avatar from t0 to t1 under key changes `events` (time, held set) sorted by time.

    Returns the pose at t1 and the held set at t1. Events at or before t0 apply from t0.
    """
    field = settings.field
    t = t0
    held = keys
    marks = [(min(max(te, t0), t1), k) for te, k in events if te <= t1]
    marks.append((t1, None))  # type: ignore[arg-type]
    for te, k in marks:
        span = te - t
        if span > 0:
            fwd, turn = keys_motion(held, settings)
            if fwd or turn:
                n = max(1, math.ceil(span / MAX_SUBSTEP - 1e-9))
                h = span / n
                for _ in range(n):
                    pose = move_avatar(pose, fwd * h, turn * h, field, robot_xy)
        t = max(t, te)
        if k is not None:
            held = k
    return pose, held


@dataclass
class Step:
    """The current step of the protocol: a phase, a questionnaire, or the end."""

    key: str  # "familiarization", "practice", "trial:N", "questionnaire:N", "end"

    @property
    def name(self) -> str:
        return split_step(self.key)[0]

    @property
    def trial(self) -> int:
        return split_step(self.key)[1]

    @property
    def is_phase(self) -> bool:
        return self.name in ("familiarization", "practice", "trial")


@dataclass
class PhaseState:
    """A running (or paused) phase."""

    record: PhaseRecord
    run: PhaseRun
    condition: Condition | None
    started: bool = False  # the first row was logged (or the phase resumes after a crash)
    resume_pending: bool = False  # the next row carries `resumed`


def make_phase(settings: Settings, participant: ParticipantRecord, phase: PhaseRecord, resumes: int = 0) -> PhaseState:
    """A fresh PhaseRun for a stored phase, with its robot (none, still, model or RW)."""
    field = settings.field
    start = Pose(*field.start)
    robot = None
    cond = phase.condition
    if phase.phase == "practice":
        robot = make_robot(None, field, np.random.default_rng(0))
    elif phase.phase == "trial":
        assert cond is not None
        rng = np.random.default_rng(derive_seed(phase.seed, "trial", phase.trial, extra=1 + resumes))
        robot = make_robot(settings.robot.config_for(cond), field, rng)
    run = PhaseRun(phase.targets, field, robot, start)
    return PhaseState(record=phase, run=run, condition=cond)


def restore_phase(state: PhaseState, last: dict[str, Any] | None) -> None:
    """After a server restart: continue at the last committed row (SPEC §5 pause semantics)."""
    if last is None:
        return
    events = set((last.get("event") or "").split(";"))
    finished = bool(events & {"reached", "skipped"})
    state.run.resume_at(
        task_index=int(last["task"]) - (0 if finished else 1),
        tick=int(last["tick"]) + 1,
        participant=Pose(float(last["px"]), float(last["py"]), float(last["p_yaw"])),
        mid_task=not finished,
    )
    state.started = True


def sample_row(
    participant_id: str,
    phase: PhaseState,
    rec: TickRecord,
    wall_time: float,
    face_world: float,
    keys: str,
    extra_events: list[str],
) -> tuple[Any, ...]:
    """One samples row in SPEC §5 column order, built by the export's own row builder."""
    ph = phase.record
    cond = phase.condition
    row = records.sample_row(
        rec,
        participant_id=participant_id,
        trial=ph.trial,
        condition=cond.label if cond is not None else "",
        psi=cond.psi if cond is not None else None,
        phase=ph.phase,
        wall_time=wall_time,
        face_yaw=face_world,
        keys=keys,
        extra_events=extra_events,
    )
    return records.sample_values(row)


@dataclass
class KeyInput:
    """Held keys and the key changes since the last tick, stamped on the server clock."""

    held: str = ""  # as of `since`
    since: float = 0.0
    events: list[tuple[float, str]] = dc_field(default_factory=list)
    last_event: float = 0.0

    def change(self, keys: str, t: float) -> None:
        t = max(t, self.last_event, self.since)
        self.last_event = t
        self.events.append((t, keys))

    def current(self) -> str:
        return self.events[-1][1] if self.events else self.held

    def held_during(self, t1: float) -> str:
        """Keys held for some time in (since, t1]: the `keys` column of the tick ending at t1.

        A key whose release reached us stamped at or before `since` was not held in this
        period, so only spans of positive length count.
        """
        letters: set[str] = set()
        t, k = self.since, self.held
        for te, nk in self.events:
            if te > t1:
                break
            if te > t:
                letters |= set(k)
            t, k = max(t, te), nk
        if t1 > t or not letters:
            letters |= set(k)
        return "".join(c for c in "WASD" if c in letters)

    def advance(self, t1: float, held_at_t1: str) -> None:
        self.events = [(te, k) for te, k in self.events if te > t1]
        self.held = held_at_t1
        self.since = t1

    def reset(self, t: float) -> None:
        self.held, self.since, self.events, self.last_event = "", t, [], t


@dataclass
class Trails:
    """The monitor's last ~60 s, one entry per tick, in fixed memory."""

    maxlen: int
    participant: Ring = dc_field(init=False)
    robot: Ring = dc_field(init=False)
    state: Ring = dc_field(init=False)  # t, c, a, est_c, est_a

    def __post_init__(self) -> None:
        self.participant = Ring(self.maxlen, 2)
        self.robot = Ring(self.maxlen, 2)
        self.state = Ring(self.maxlen, 5)

    def clear(self) -> None:
        self.participant.clear()
        self.robot.clear()
        self.state.clear()


def face_world(body_yaw: float, face_offset: float) -> float:
    return wrap(body_yaw + face_offset)
