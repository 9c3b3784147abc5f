"""Who may stand where: walls, poles and the robot block bodies (docs/PROTOCOL.md)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from model.geometry import Pose, keep_distance
from model.params import FieldConfig

XY = tuple[float, float]


class Stride(NamedTuple):
    """One sub-step of the participant's walking: `forward` metres after `turn` rad, ending at time `t`."""

    t: float
    forward: float
    turn: float


def clamp_to_walls(p: XY, field: FieldConfig) -> XY:
    hx = field.width / 2 - field.wall_margin
    hy = field.height / 2 - field.wall_margin
    return min(max(p[0], -hx), hx), min(max(p[1], -hy), hy)


def block(before: XY, after: XY, field: FieldConfig, robot: XY | None = None, robot_radius: float | None = None) -> XY:
    """Where a body that wanted to step `before -> after` ends up: it slides along obstacles."""
    p = clamp_to_walls(after, field)
    d = field.stop_pole
    for pole in field.poles.values():
        # A pole at least d away along either axis is at least d away: keep_distance would
        # return p unchanged, so its two square roots are skipped (the avatar's hot path).
        if abs(p[0] - pole[0]) < d and abs(p[1] - pole[1]) < d:
            p = keep_distance(before, p, pole, d)
    if robot is not None:
        r = field.stop_robot if robot_radius is None else robot_radius
        p = keep_distance(before, p, robot, r)
    return clamp_to_walls(p, field)


def move_avatar(pose: Pose, forward: float, turn: float, field: FieldConfig, robot: XY | None) -> Pose:
    """The participant's keyboard motion: `forward` metres along the body yaw after `turn` rad."""
    yaw = math.atan2(math.sin(pose.yaw + turn), math.cos(pose.yaw + turn))
    want = (pose.x + forward * math.cos(yaw), pose.y + forward * math.sin(yaw))
    x, y = block((pose.x, pose.y), want, field, robot)
    return Pose(x, y, yaw)


def walk(pose: Pose, strides: Sequence[Stride], field: FieldConfig, robot: XY | None) -> tuple[Pose, list[float]]:
    """The avatar through `strides`, each blocked by the walls, the poles and the robot at
    `robot`; and the times of the strides that something cut short by more than half (the
    participant walked into it)."""
    bumps: list[float] = []
    for s in strides:
        before = pose
        pose = move_avatar(pose, s.forward, s.turn, field, robot)
        if s.forward and math.hypot(pose.x - before.x, pose.y - before.y) < 0.5 * abs(s.forward):
            bumps.append(s.t)
    return pose, bumps


def confine(before: Pose, after: Pose, other: Pose, field: FieldConfig | None, d_min: float) -> Pose:
    """A robot's step `before -> after`, kept off the walls and poles and `d_min` from `other`."""
    x, y = after.x, after.y
    if field is not None:
        x, y = block((before.x, before.y), (x, y), field)
    x, y = keep_distance((before.x, before.y), (x, y), (other.x, other.y), d_min)
    return Pose(x, y, after.yaw)
