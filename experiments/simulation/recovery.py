"""How well h reads a person who drives the keyboard avatar (docs/MODEL.md, "Estimation h").

A *keyboard agent* has a true state (c, a) toward the robot and acts by f, but through the
avatar: it walks only where it faces, at 1.2 m/s or not at all (W held for the share of
ticks that f's speed asks for, as a sigma-delta modulator), and turns at 90 deg/s or not
at all (A/D). When f wants it to move it turns toward f's walking direction; when f wants
no walk it turns as f's acceptance asks (toward the robot for a > 0, away for a < 0).
The robot, still at the origin, estimates the state each tick with the paper's one-step
h or the windowed one; we compare the estimates with the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from model.behaviour import social_gradient, social_step
from model.estimation import Estimator
from model.field import move_avatar
from model.geometry import Pose, relative, wrap
from model.params import DT, PARTICIPANT_BEHAVIOUR, EstimatorConfig, FieldConfig

FIELD = FieldConfig()
ROBOT = Pose(0.0, 0.0, 0.0)
SUBSTEPS = 2


def keyboard_agent_path(state: tuple[float, float], start: Pose, robot: Pose, ticks: int, field: FieldConfig = FIELD) -> list[Pose]:
    """Poses of a keyboard agent acting by f toward a still robot for `ticks` ticks."""
    b = PARTICIPANT_BEHAVIOUR
    pose = start
    out = [pose]
    duty = 0.0  # sigma-delta accumulator of the wanted speed fraction
    for _ in range(ticks):
        dx, dy, dyaw = social_step(social_gradient(pose, robot, b), state, b)
        speed = math.hypot(dx, dy) / (b.max_speed * DT)
        fwd = turn = 0.0
        if speed > 0.05:
            err = wrap(math.atan2(dy, dx) - pose.yaw)
            turn = math.copysign(min(field.turn_speed, abs(err) / DT), err) if abs(err) > math.radians(2.0) else 0.0
            duty += speed
            if abs(err) < math.radians(30.0) and duty >= 1.0:
                duty -= 1.0
                fwd = field.walk_speed
        elif abs(dyaw) > 0.5 * field.turn_speed * DT:
            turn = math.copysign(field.turn_speed, dyaw)
        h = DT / SUBSTEPS
        for _ in range(SUBSTEPS):
            pose = move_avatar(pose, fwd * h, turn * h, field, (robot.x, robot.y))
        out.append(pose)
    return out


@dataclass
class Recovery:
    method: str
    window_s: float
    n: int  # estimates scored
    c_within: float  # share with |c_hat - c| <= tol
    a_within: float
    c_mae: float
    a_mae: float
    saturated: float  # share of estimates with a component at +-1


def recovery(
    method: str, window_s: float = 0.5, cases: int = 60, ticks: int = 60, warmup: int = 10, seed: int = 0, tol: float = 0.25
) -> Recovery:
    """Score h on `cases` keyboard agents with random states and starts 1.5-3.5 m from the robot."""
    rng = np.random.default_rng(seed)
    cfg = EstimatorConfig(method=method, window_s=window_s)  # type: ignore[arg-type]
    ce: list[float] = []
    ae: list[float] = []
    sat = 0
    for _ in range(cases):
        c, a = (float(v) for v in rng.uniform(-1, 1, 2))
        r, bearing, yaw = rng.uniform(1.5, 3.5), rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)
        start = Pose(r * math.cos(bearing), r * math.sin(bearing), yaw)
        path = keyboard_agent_path((c, a), start, ROBOT, ticks)
        est = Estimator(cfg, PARTICIPANT_BEHAVIOUR)
        for k, (p0, p1) in enumerate(zip(path, path[1:])):
            ec, ea = est.update(ROBOT, p0, p1)
            if k >= warmup and relative(ROBOT, p1).r <= 3.5:
                ce.append(abs(ec - c))
                ae.append(abs(ea - a))
                sat += abs(ec) >= 1.0 or abs(ea) >= 1.0
    cerr, aerr = np.array(ce), np.array(ae)
    return Recovery(
        method, window_s if method != "one-step" else 0.0, int(cerr.size),
        float(np.mean(cerr <= tol)), float(np.mean(aerr <= tol)), float(cerr.mean()), float(aerr.mean()), sat / max(cerr.size, 1),
    )  # fmt: skip
