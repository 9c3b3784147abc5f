"""Estimation h (paper Eq. 1-2, SPEC §3.3): the grid state whose f best explains a move.

    s_hat = argmax_s L(s),  L = 1 - l(f(x, s) - Delta_2 x),  l = min(1, |e| / (2 sqrt 3))

`e` is the difference between the predicted and the observed change of x = (r, theta_obs,
theta_other), each component divided by the largest change one tick can make, so that
metres and radians weigh alike. All candidates are evaluated at once: the geometry is
computed once (`social_gradient`), then every candidate costs a few array operations.
Ties go to the candidate nearest the previous estimate.
"""

from __future__ import annotations

import math

import numpy as np

from model.behaviour import social_gradient
from model.geometry import Pose, relative
from model.params import DT, Behaviour, EstimatorConfig

_L_SATURATION_SQ = 12.0  # (2 sqrt 3)^2: beyond this every candidate has L = 0
_TIE = 1e-9  # candidates whose squared error is within this of the best are ties


class Grid:
    """Candidate states: C varies along axis 0, A along axis 1."""

    def __init__(self, cfg: EstimatorConfig):
        n = cfg.n_per_axis
        self.values = np.linspace(-1.0, 1.0, n)
        self.c = self.values[:, None]
        self.a = self.values[None, :]
        self.resolution = cfg.resolution

    def nearest_tie(self, mask: np.ndarray, previous: tuple[float, float]) -> tuple[float, float]:
        ci, ai = np.nonzero(mask)
        d2 = (self.values[ci] - previous[0]) ** 2 + (self.values[ai] - previous[1]) ** 2
        k = int(np.argmin(d2))
        return float(self.values[ci[k]]), float(self.values[ai[k]])


def likelihood(
    grid: Grid, observer: Pose, other_before: Pose, other_after: Pose, b: Behaviour
) -> np.ndarray:
    """L for every candidate (shape of the grid): how well f(x, s) reproduces the move."""
    return 1.0 - np.sqrt(np.minimum(_squared_error(grid, observer, other_before, other_after, b), _L_SATURATION_SQ)) / (
        2.0 * math.sqrt(3.0)
    )


def _squared_error(grid: Grid, observer: Pose, before: Pose, after: Pose, b: Behaviour) -> np.ndarray:
    # The other is the acting agent: its gradient is taken toward the observer.
    gr = social_gradient(before, observer, b)
    # The same saturation as behaviour.saturate, on every candidate at once.
    f_r = np.tanh(b.speed_gain * (grid.c * gr.g1r + grid.a * gr.g2r))
    f_t = np.sqrt(np.maximum(0.0, 1.0 - f_r * f_r)) * np.tanh(b.speed_gain * (grid.c * gr.g1t + grid.a * gr.g2t))
    step = b.max_speed * DT
    # Only the acceptance row matters for the turn: 41 values, broadcast over c.
    dyaw = b.turn_rate * DT * np.tanh(b.turn_gain * gr.y2 * grid.a)
    # Predicted pose of the other relative to the observer (observer held fixed).
    qx = (before.x - observer.x) + step * (f_r * gr.ux - f_t * gr.uy)
    qy = (before.y - observer.y) + step * (f_r * gr.uy + f_t * gr.ux)
    r_pred = np.hypot(qx, qy)
    bearing = np.arctan2(qy, qx)  # of the other, from the observer
    th_obs = np.abs(np.mod(bearing - observer.yaw + np.pi, 2 * np.pi) - np.pi)
    th_oth = np.abs(np.mod(bearing - before.yaw - dyaw, 2 * np.pi) - np.pi)  # bearing + pi - yaw, wrapped

    seen = relative(observer, after)
    r0 = max(math.hypot(before.x - observer.x, before.y - observer.y), 1e-6)
    s_r = step
    s_obs = step / r0
    s_oth = b.turn_rate * DT + step / r0
    return (
        ((r_pred - seen.r) / s_r) ** 2
        + ((th_obs - seen.theta_ij) / s_obs) ** 2
        + ((th_oth - seen.theta_ji) / s_oth) ** 2
    )


def estimate(
    grid: Grid,
    observer: Pose,
    other_before: Pose,
    other_after: Pose,
    b: Behaviour,
    previous: tuple[float, float],
) -> tuple[float, float]:
    """h: the other's state (c_hat, a_hat) toward the observer, from its move over one tick."""
    err = np.minimum(_squared_error(grid, observer, other_before, other_after, b), _L_SATURATION_SQ)
    best = err.min()
    return grid.nearest_tie(err <= best + _TIE, previous)


def estimate_naive(
    grid: Grid,
    observer: Pose,
    other_before: Pose,
    other_after: Pose,
    b: Behaviour,
    previous: tuple[float, float],
) -> tuple[float, float]:
    """The same search as a plain Python loop over candidates: the benchmark's baseline."""
    from model.behaviour import behave  # local: only the baseline needs the scalar path

    seen = relative(observer, other_after)
    r0 = max(math.hypot(other_before.x - observer.x, other_before.y - observer.y), 1e-6)
    step = b.max_speed * DT
    scales = (step, step / r0, b.turn_rate * DT + step / r0)
    no_min = b.model_copy(update={"min_distance": 0.0})
    errs: list[tuple[float, float, float]] = []
    for c in grid.values:
        for a in grid.values:
            p = behave(other_before, observer, (float(c), float(a)), no_min)
            x = relative(observer, p)
            e = sum(((u - v) / s) ** 2 for u, v, s in zip(x, seen, scales))
            errs.append((min(e, _L_SATURATION_SQ), float(c), float(a)))
    best = min(e for e, _, _ in errs)
    ties = [(c, a) for e, c, a in errs if e <= best + _TIE]
    return min(ties, key=lambda s: (s[0] - previous[0]) ** 2 + (s[1] - previous[1]) ** 2)
