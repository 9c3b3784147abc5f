"""The agents of SPEC §3.5. Each owns its state; the trial engine (trial.py) owns the scene.

A robot has `pose`, `reset(pose)` and `step(other_before, other_after, field)`; the model
robot also exposes its state and its estimate of the participant.
"""

from __future__ import annotations

import math

import numpy as np

from model.behaviour import behave, saturate, social_gradient
from model.estimation import Grid, estimate
from model.field import block
from model.geometry import Pose, keep_distance, wrap
from model.params import DT, FieldConfig, ModelRobotConfig, ParticipantConfig, RandomWalkerConfig, State
from model.update import consider

XY = tuple[float, float]


class ModelRobot:
    """Estimates the participant (h), adapts its state by psi (g), and acts on it (f)."""

    kind = "model"

    def __init__(self, cfg: ModelRobotConfig, pose: Pose):
        self.cfg = cfg
        self.grid = Grid(cfg.estimator)
        self.pose = pose
        self.state: tuple[float, float] = (cfg.initial.c, cfg.initial.a)
        # Before any observation the estimate is neutral: ties then go toward (0, 0).
        self.est: tuple[float, float] = (0.0, 0.0)

    def reset(self, pose: Pose) -> None:
        self.pose = pose
        if self.cfg.reset_each_task:
            self.state = (self.cfg.initial.c, self.cfg.initial.a)
            self.est = (0.0, 0.0)

    def step(self, other_before: Pose, other_after: Pose, field: FieldConfig | None = None) -> Pose:
        self.est = estimate(self.grid, self.pose, other_before, other_after, self.cfg.observed, self.est)
        self.state = consider(self.state, self.est, self.cfg.psi)
        nxt = behave(self.pose, other_after, self.state, self.cfg.behaviour)
        self.pose = _confine(self.pose, nxt, other_after, field, self.cfg.behaviour.min_distance)
        return self.pose


class StillRobot:
    """The practice phase's robot: present, at home, facing the participant, never moving."""

    kind = "still"

    def __init__(self, pose: Pose):
        self.pose = pose

    def reset(self, pose: Pose) -> None:
        self.pose = pose

    def step(self, other_before: Pose, other_after: Pose, field: FieldConfig | None = None) -> Pose:
        return self.pose


class RandomWalker:
    """The RW control: a random heading process at the model robot's speed, ignoring the participant."""

    kind = "rw"

    def __init__(self, cfg: RandomWalkerConfig, pose: Pose, rng: np.random.Generator, min_distance: float = 0.6):
        self.cfg = cfg
        self.rng = rng
        self.min_distance = min_distance
        self.pose = pose
        self.reset(pose)

    def reset(self, pose: Pose) -> None:
        # A random start heading: facing the participant would walk it toward them.
        self.pose = Pose(pose.x, pose.y, float(self.rng.uniform(-math.pi, math.pi)))

    def step(self, other_before: Pose, other_after: Pose, field: FieldConfig | None = None) -> Pose:
        p = self.pose
        yaw = p.yaw + self.cfg.heading_sigma * math.sqrt(DT) * float(self.rng.standard_normal())
        if field is not None and _near_wall((p.x, p.y), field, self.cfg.wall_margin):
            # Turn back toward the centre at up to 90 deg/s: it stays in bounds and never sticks.
            to_centre = math.atan2(-p.y, -p.x)
            yaw += max(-math.pi / 2 * DT, min(math.pi / 2 * DT, wrap(to_centre - yaw)))
        yaw = wrap(yaw)
        step = self.cfg.speed * DT
        nxt = Pose(p.x + step * math.cos(yaw), p.y + step * math.sin(yaw), yaw)
        self.pose = _confine(p, nxt, other_after, field, self.min_distance)
        return self.pose


class SimulatedParticipant:
    """The model plus a goal term: walks to its target while reacting to the robot."""

    def __init__(self, cfg: ParticipantConfig, pose: Pose, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.grid = Grid(cfg.estimator)
        self.pose = pose
        self.state: tuple[float, float] = (cfg.initial.c, cfg.initial.a)
        self.est: tuple[float, float] = (0.0, 0.0)

    def social_state(self, object_task: bool) -> tuple[float, float]:
        # Toward the object it wants the robot; afterwards its running state is back.
        s: State = self.cfg.approach_state
        return (s.c, s.a) if object_task else self.state

    def step(
        self,
        target: XY,
        object_task: bool,
        robot_before: Pose | None,
        robot_after: Pose | None,
        field: FieldConfig,
    ) -> Pose:
        b = self.cfg.behaviour
        p = self.pose
        sx = sy = 0.0
        if robot_after is not None:
            before = robot_before if robot_before is not None else robot_after
            self.est = estimate(self.grid, p, before, robot_after, self.cfg.observed, self.est)
            if not object_task:
                self.state = consider(self.state, self.est, self.cfg.psi)
            c, a = self.social_state(object_task)
            g = social_gradient(p, robot_after, b)
            f_r, f_t = saturate(c * g.g1r + a * g.g2r, c * g.g1t + a * g.g2t, b.speed_gain)
            sx, sy = f_r * g.ux - f_t * g.uy, f_r * g.uy + f_t * g.ux
        w = self.cfg.goal_weight_object if object_task else self.cfg.goal_weight_pole
        tx, ty = target[0] - p.x, target[1] - p.y
        dist = math.hypot(tx, ty)
        if dist > 1e-9:
            sx += w * tx / dist
            sy += w * ty / dist
        want = math.hypot(sx, sy)
        # Walk at full speed unless social pull cancels the goal: then slow down, as people do.
        speed = b.max_speed * min(1.0, want / w if w > 0 else want)
        dx = dy = 0.0
        if want > 1e-12:
            dx, dy = speed * DT * sx / want, speed * DT * sy / want
        if self.cfg.noise_pos:
            dx += self.cfg.noise_pos * float(self.rng.standard_normal())
            dy += self.cfg.noise_pos * float(self.rng.standard_normal())
        yaw = p.yaw
        if math.hypot(dx, dy) > 1e-6:
            turn = wrap(math.atan2(dy, dx) - yaw)
            yaw += max(-b.turn_rate * DT, min(b.turn_rate * DT, turn))
        if self.cfg.noise_yaw:
            yaw += self.cfg.noise_yaw * float(self.rng.standard_normal())
        nxt = Pose(p.x + dx, p.y + dy, wrap(yaw))
        robot_xy = (robot_after.x, robot_after.y) if robot_after is not None else None
        x, y = block((p.x, p.y), (nxt.x, nxt.y), field, robot_xy)
        if robot_xy is not None:
            x, y = keep_distance((p.x, p.y), (x, y), robot_xy, b.min_distance)
        self.pose = Pose(x, y, nxt.yaw)
        return self.pose


def _near_wall(p: XY, field: FieldConfig, margin: float) -> bool:
    return abs(p[0]) > field.width / 2 - field.wall_margin - margin or abs(p[1]) > field.height / 2 - field.wall_margin - margin


def _confine(before: Pose, after: Pose, other: Pose, field: FieldConfig | None, d_min: float) -> Pose:
    x, y = after.x, after.y
    if field is not None:
        x, y = block((before.x, before.y), (x, y), field)
    x, y = keep_distance((before.x, before.y), (x, y), (other.x, other.y), d_min)
    return Pose(x, y, after.yaw)
