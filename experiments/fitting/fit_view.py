"""What the fitted participant saw of the robot at a logged row (docs/FIT.md, "What the participant saw").

The simulated participant (model/perception.py, model/participant.py) sees the robot only
inside its field of view around where it looks (the log's `p_face_yaw`), remembers the last
pose it saw, forgets it when it looks at that place and the robot is not there, feeds h a
move only when it saw the robot on two ticks running, and reads the robot's motion over its
visual integration time. `Viewer` replays those rules on the logged true poses and view
direction, without the errors the log does not record, so the fit's state relaxes while the
robot is out of view and its wanted heading reacts to the remembered robot, as the
participant's did. With `field_of_view_deg = None` (or a log from a page without a view
direction) every row is in view.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from model.geometry import Pose, wrap
from model.params import DT, ParticipantConfig

#: A remembered robot well inside the view (this far from its edge) and not there is
#: forgotten (model/participant.py `_look`).
FORGET_MARGIN_DEG = 15.0


@dataclass(frozen=True)
class Sight:
    move: tuple[Pose, Pose] | None  # (before, after) for h, or None: not seen, or just found again
    unseen: bool  # out of view this row: the state relaxes toward the baseline
    robot: Pose | None  # where it believed the robot was: seen now, or remembered
    velocity: tuple[float, float]  # the robot's velocity as seen (m/s); (0, 0) when unseen


class Viewer:
    """One trial's view of the robot, row by row (`new_task` at each task start)."""

    def __init__(self, cfg: ParticipantConfig):
        p = cfg.perception
        self.fov = None if p.field_of_view_deg is None else math.radians(p.field_of_view_deg)
        self.forget = None if p.field_of_view_deg is None else math.radians(p.field_of_view_deg / 2 - FORGET_MARGIN_DEG)
        self.literature = p.model == "literature"
        self.keep = math.exp(-DT / cfg.perceive_tau)  # the earlier models' smoothing of the seen velocity
        self.recent: deque[np.ndarray] = deque(maxlen=max(1, round(p.integration_s / DT)))
        self.new_task()

    def new_task(self) -> None:
        self.memory: Pose | None = None
        self.last: Pose | None = None  # the robot's pose on the previous row, if seen then
        self.unseen_s = 0.0
        self.velocity = (0.0, 0.0)
        self.recent.clear()

    def _bearing_off(self, me: Pose, face: float, robot: Pose) -> float:
        return abs(wrap(math.atan2(robot.y - me.y, robot.x - me.x) - face))

    def look(self, me: Pose, face: float, before: Pose, after: Pose) -> Sight:
        """The row where it stood at `me` looking along `face` and the robot moved from `before` to `after`."""
        move = None
        if self.fov is not None and self._bearing_off(me, face, after) > self.fov / 2:
            self.unseen_s += DT
            self.velocity = (0.0, 0.0)
            self.last = None
        else:
            self.unseen_s = 0.0
            if self.literature:
                if self.last is None:
                    self.recent.clear()  # found again: the motion system starts on what it sees now
                self.recent.append(np.array([after.x - before.x, after.y - before.y, wrap(after.yaw - before.yaw)]))
                m = np.mean(self.recent, axis=0)
                self.velocity = (float(m[0]) / DT, float(m[1]) / DT)
                pair = (Pose(after.x - m[0], after.y - m[1], wrap(after.yaw - m[2])), after)
            else:
                pair = (self.last, after) if self.last is not None else None
                if self.last is not None:
                    k = self.keep
                    vx, vy = (after.x - self.last.x) / DT, (after.y - self.last.y) / DT
                    self.velocity = (k * self.velocity[0] + (1 - k) * vx, k * self.velocity[1] + (1 - k) * vy)
            move = pair if self.last is not None else None
            self.last = self.memory = after
        if (
            self.memory is not None
            and self.forget is not None
            and self.unseen_s > 0.0
            and self._bearing_off(me, face, self.memory) <= self.forget
        ):
            self.memory = None  # it looked where the robot was and did not find it there
        return Sight(move, self.unseen_s > 0.0, self.memory, self.velocity)
