"""Behaviour generation f(x, s; phi) (SPEC §3.2, the reference form).

Involvement intensity I(r, theta) = kappa(r) (1 + cos theta) / 2 with
kappa(r) = exp(-max(r - r0, 0) / lambda). Satisfaction of agent i:

    S_i = c_i I(r, theta_ji) + a_i I(r, theta_ij)

Each tick the agent takes one bounded step up the gradient of S_i in its own position
and yaw. Because S is linear in (c, a), the gradient is c * G1 + a * G2 (position) and
a * Y2 (yaw), where G1, G2, Y2 depend on the geometry only: `social_gradient` computes
them once and the estimator evaluates every candidate state from them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from model.geometry import Pose, wrap
from model.params import DT, Behaviour, State


class Gradient(NamedTuple):
    """Geometry-only parts of grad S for agent i facing agent j."""

    g1x: float  # d I(r, theta_ji) / d p_i  (the control term)
    g1y: float
    g2x: float  # d I(r, theta_ij) / d p_i  (the acceptance term)
    g2y: float
    y2: float  # d I(r, theta_ij) / d yaw_i (only acceptance depends on own yaw)


def kappa(r: float, b: Behaviour) -> float:
    return math.exp(-max(r - b.personal_distance, 0.0) / b.range)


def social_gradient(me: Pose, other: Pose, b: Behaviour) -> Gradient:
    dx, dy = other.x - me.x, other.y - me.y
    r = math.hypot(dx, dy)
    if r < 1e-9:
        return Gradient(0.0, 0.0, 0.0, 0.0, 0.0)
    ux, uy = dx / r, dy / r
    nx, ny = -uy, ux  # +90 deg from u: the direction in which both bearings grow
    k = kappa(r, b)
    # d kappa / dr is -kappa / lambda beyond r0 and 0 inside: the radial pull stops at r0.
    pull = k / b.range if r > b.personal_distance else 0.0
    bearing = math.atan2(dy, dx)
    e_ij = wrap(bearing - me.yaw)  # where the other is, off my front
    e_ji = wrap(bearing + math.pi - other.yaw)  # where I am, off the other's front
    tang = k / (2.0 * r)
    # Moving by dp turns both bearings by -(n . dp) / r, hence the +sin terms along n.
    g1r = pull * (1.0 + math.cos(e_ji)) / 2.0
    g2r = pull * (1.0 + math.cos(e_ij)) / 2.0
    g1t = tang * math.sin(e_ji)
    g2t = tang * math.sin(e_ij)
    return Gradient(
        g1r * ux + g1t * nx,
        g1r * uy + g1t * ny,
        g2r * ux + g2t * nx,
        g2r * uy + g2t * ny,
        k * math.sin(e_ij) / 2.0,
    )


def social_step(grad: Gradient, s: State | tuple[float, float], b: Behaviour) -> tuple[float, float, float]:
    """(dx, dy, dyaw) of one tick for state s: bounded steps up grad S."""
    c, a = (s.c, s.a) if isinstance(s, State) else s
    gx = c * grad.g1x + a * grad.g2x
    gy = c * grad.g1y + a * grad.g2y
    n = math.hypot(gx, gy)
    # tanh saturates speed and turn smoothly at their maxima; tanh(k n)/n -> k as n -> 0.
    scale = b.max_speed * DT * (math.tanh(b.speed_gain * n) / n if n > 1e-300 else b.speed_gain)
    dyaw = b.turn_rate * DT * math.tanh(b.turn_gain * a * grad.y2)
    return gx * scale, gy * scale, dyaw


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


def behave(me: Pose, other: Pose, s: State | tuple[float, float], b: Behaviour) -> Pose:
    """f: the agent's next pose after one tick of social behaviour toward `other`."""
    dx, dy, dyaw = social_step(social_gradient(me, other, b), s, b)
    x, y = keep_distance((me.x, me.y), (me.x + dx, me.y + dy), (other.x, other.y), b.min_distance)
    return Pose(x, y, wrap(me.yaw + dyaw))
