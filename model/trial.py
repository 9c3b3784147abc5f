"""One phase of the protocol (familiarization, practice or a trial) as a pure state machine.

The server feeds it the participant's walking from the keyboard (strides, which `step`
walks through the field), the headless simulation a simulated participant's pose; both
get the same robot reset, reach rule and events. Each call of `step` is one 50 ms tick
and returns the record the logger writes a row of.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field as dc_field

from model.field import Stride, walk
from model.geometry import Pose, face_world, facing
from model.params import FieldConfig
from model.robots.base import Robot
from model.tasks import Target, TaskKind, parse_target

XY = tuple[float, float]


@dataclass(frozen=True)
class TickRecord:
    tick: int  # 50 ms periods of active time since the phase began
    task: int  # 1-based
    target: str  # the target's label (model/tasks/: "pole:K" or "object")
    target_xy: XY
    participant: Pose
    robot: Pose | None
    robot_state: tuple[float, float] | None  # (c, a) of a model robot
    robot_est: tuple[float, float] | None  # its estimate (c_hat, a_hat) of the participant
    events: tuple[str, ...] = dc_field(default_factory=tuple)
    face_yaw: float | None = None  # the participant's face in the world, when the step was told it
    bumped: bool = False  # the step's walking ran into a wall, a pole or the robot
    next_target: str | None = None  # the target after this tick (the next task's once this one ended); None: the phase is over


class PhaseRun:
    """The tasks of one phase, ticked one 50 ms period at a time."""

    def __init__(self, targets: list[str], field: FieldConfig, robot: Robot | None, participant: Pose):
        if not targets:
            raise ValueError("a phase needs at least one target")
        self._goals: list[Target] = [parse_target(t) for t in targets]  # read once; labels stay as given
        needy = next((g.kind for g in self._goals if g.kind.toward_robot and robot is None), None)
        if needy is not None:
            raise ValueError(f"{needy.key} targets need a robot")
        self.targets = list(targets)
        self.field = field
        self.robot = robot
        self.participant = participant  # the last logged pose
        self.task_index = 0
        self.tick = 0
        self._started = False
        self._fresh = False  # begun, but its first tick not yet logged
        self._skip = False

    @property
    def done(self) -> bool:
        return self.task_index >= len(self.targets)

    @property
    def started(self) -> bool:
        """The current task has begun (its `task_start` row is logged or due)."""
        return self._started

    @property
    def target(self) -> str:
        return self.targets[min(self.task_index, len(self.targets) - 1)]

    @property
    def goal(self) -> Target:
        """The current target as a value (its kind and index)."""
        return self._goals[min(self.task_index, len(self._goals) - 1)]

    @property
    def target_kind(self) -> TaskKind:
        return self.goal.kind

    def _robot_pose(self) -> Pose | None:
        return self.robot.pose if self.robot is not None else None

    def _robot_xy(self) -> XY | None:
        return (self.robot.pose.x, self.robot.pose.y) if self.robot is not None else None

    def target_position(self) -> XY:
        return self.goal.position(self.field, self._robot_pose())

    def robot_home(self, participant: Pose) -> None:
        """Robot back at home facing the participant (a random walker picks its own heading)."""
        if self.robot is not None:
            home = self.field.home
            self.robot.reset(Pose(home[0], home[1], facing(home, (participant.x, participant.y))))

    def prepare(self) -> bool:
        """Begin the current task if it has not begun; True if this tick is its first."""
        if self._started or self.done:
            return False
        self._started = True
        self._fresh = True
        self.robot_home(self.participant)
        return True

    def skip(self) -> None:
        """The experimenter skips the current task: it ends at the next tick, marked `skipped`."""
        self._skip = True

    def interrupt(self) -> None:
        """After a pause the task continues with the robot at home (docs/DATA.md)."""
        if self._started:
            self.robot_home(self.participant)

    def resume_at(self, task_index: int, tick: int, participant: Pose, mid_task: bool) -> None:
        """Continue a phase rebuilt from its log after a restart; the next row is `tick`.

        Mid-task, the task goes on as after any pause: robot at home, participant at the
        last logged pose, and no second `task_start`.
        """
        self.task_index = task_index
        self.tick = tick
        self.participant = participant
        self._skip = False
        self._fresh = False
        self._started = mid_task and not self.done
        if self._started:
            self.robot_home(participant)

    def reached(self, p: Pose) -> bool:
        return self.goal.reached(p, self.field, self._robot_pose())

    def step(self, participant: Pose, strides: Sequence[Stride] = (), face_offset: float | None = None) -> TickRecord:
        """One tick: the participant is at `participant`, or walks from there through `strides`
        (blocked by the robot where it stood); the robot responds; the task is checked.
        `face_offset`, the face's yaw against the body, gives the record the face's world yaw."""
        if self.done:
            raise RuntimeError("the phase is over")
        bumped = False
        if strides:
            participant, bumps = walk(participant, strides, self.field, self._robot_xy())
            bumped = bool(bumps)
        events: list[str] = []
        self.prepare()
        first, self._fresh = self._fresh, False
        if first:
            events.append("task_start")
        before = participant if first else self.participant
        if self.robot is not None:
            self.robot.step(before, participant, self.field)
        self.participant = participant
        task, target, target_xy = self.task_index + 1, self.target, self.target_position()
        if self._skip:
            events.append("skipped")
        elif self.reached(participant):
            events.append("reached")
        tick = self.tick
        if self._skip or "reached" in events:
            self._skip = False
            self._started = False
            self.task_index += 1
        self.tick += 1
        robot = self.robot
        return TickRecord(
            tick=tick,
            task=task,
            target=target,
            target_xy=target_xy,
            participant=participant,
            robot=robot.pose if robot is not None else None,
            robot_state=getattr(robot, "state", None),
            robot_est=getattr(robot, "est", None),
            events=tuple(events),
            face_yaw=None if face_offset is None else face_world(participant.yaw, face_offset),
            bumped=bumped,
            next_target=None if self.done else self.target,
        )
