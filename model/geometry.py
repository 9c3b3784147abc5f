"""Poses and the relative environment x_ij = (r, theta_ij, theta_ji) of docs/MODEL.md."""

from __future__ import annotations

import math
from typing import NamedTuple


class Pose(NamedTuple):
    """Position (m) and body yaw (rad, counter-clockwise from +x)."""

    x: float
    y: float
    yaw: float


def wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def face_world(body_yaw: float, face_offset: float) -> float:
    """The face's yaw in the world, from the body's and the face's against it."""
    return wrap(body_yaw + face_offset)


class Relative(NamedTuple):
    """x_ij seen from agent i: distance, |angle of j off i's front|, |angle of i off j's front|."""

    r: float
    theta_ij: float
    theta_ji: float


def relative(i: Pose, j: Pose) -> Relative:
    dx, dy = j.x - i.x, j.y - i.y
    r = math.hypot(dx, dy)
    bearing = math.atan2(dy, dx)
    return Relative(
        r,
        abs(wrap(bearing - i.yaw)),
        abs(wrap(bearing + math.pi - j.yaw)),
    )


def facing(frm: tuple[float, float], to: tuple[float, float]) -> float:
    """Yaw that points from `frm` to `to` (0 if they coincide)."""
    dx, dy = to[0] - frm[0], to[1] - frm[1]
    return math.atan2(dy, dx) if (dx or dy) else 0.0


def keep_distance(before: tuple[float, float], after: tuple[float, float], other: tuple[float, float], d_min: float) -> tuple[float, float]:
    """Stop a step from closing in below d_min (or below the current distance, if already closer).

    The position is pulled back along the line from the other, so no agent ever walks
    through another and one already too close is never teleported.
    """
    r_before = math.hypot(before[0] - other[0], before[1] - other[1])
    limit = min(d_min, r_before)
    dx, dy = after[0] - other[0], after[1] - other[1]
    r_after = math.hypot(dx, dy)
    if r_after >= limit:
        return after
    if r_after < 1e-12:
        return before
    return other[0] + dx * limit / r_after, other[1] + dy * limit / r_after
