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
from model.geometry import Pose, relative, wrap, wrap_array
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
        # Work arrays of the search, reused every tick (one Grid per agent: not shared).
        self.scratch = tuple(np.empty((n, n)) for _ in range(5))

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


def _abs_wrap(d: np.ndarray) -> np.ndarray:
    """|wrap(d)| for d in [-2 pi, 2 pi], in place: pi - ||d| - pi| needs no modulo."""
    np.abs(d, out=d)
    d -= np.pi
    np.abs(d, out=d)
    np.subtract(np.pi, d, out=d)
    return d


def _squared_error(grid: Grid, observer: Pose, before: Pose, after: Pose, b: Behaviour) -> np.ndarray:
    # The other is the acting agent: its gradient is taken toward the observer. Scalars
    # are folded into the 41-value axes first so each full-grid step is one array pass,
    # written into the grid's scratch buffers (this is the robot's per-tick hot path).
    gr = social_gradient(before, observer, b)
    k = b.speed_gain
    step = b.max_speed * DT
    f_r, f_t, qx, qy, t1 = grid.scratch
    # The same saturation as behaviour.saturate, on every candidate at once.
    np.add(grid.c * (k * gr.g1r), grid.a * (k * gr.g2r), out=f_r)
    np.tanh(f_r, out=f_r)
    np.add(grid.c * (k * gr.g1t), grid.a * (k * gr.g2t), out=f_t)
    np.tanh(f_t, out=f_t)
    np.multiply(f_r, f_r, out=t1)
    np.subtract(1.0, t1, out=t1)
    np.sqrt(t1, out=t1)
    f_t *= t1
    # Predicted position of the other relative to the observer (observer held fixed).
    np.multiply(f_r, step * gr.ux, out=qx)
    np.multiply(f_t, step * gr.uy, out=t1)
    qx -= t1
    qx += before.x - observer.x
    np.multiply(f_r, step * gr.uy, out=qy)
    np.multiply(f_t, step * gr.ux, out=t1)
    qy += t1
    qy += before.y - observer.y

    seen = relative(observer, after)
    r0 = max(math.hypot(before.x - observer.x, before.y - observer.y), 1e-6)
    err = qx * qx  # np.hypot is several times slower than this on small arrays
    np.multiply(qy, qy, out=t1)
    err += t1
    np.sqrt(err, out=err)
    err -= seen.r
    err *= 1.0 / step
    np.square(err, out=err)
    bearing = np.arctan2(qy, qx, out=f_r)  # of the other, from the observer; f_r is free now
    np.subtract(bearing, wrap(observer.yaw), out=t1)
    th = _abs_wrap(t1)
    th -= seen.theta_ij
    th *= r0 / step
    np.square(th, out=th)
    err += th
    # Only the acceptance row matters for the turn: 41 values, broadcast over c.
    # |wrap(bearing + pi - yaw')| = |wrap(bearing - wrap(yaw' - pi))|, in range for _abs_wrap.
    yaw_back = wrap_array(before.yaw + b.turn_rate * DT * np.tanh(b.turn_gain * gr.y2 * grid.a) - np.pi)
    np.subtract(bearing, yaw_back, out=t1)
    th = _abs_wrap(t1)
    th -= seen.theta_ji
    th *= 1.0 / (b.turn_rate * DT + step / r0)
    np.square(th, out=th)
    err += th
    return err


def estimate(
    grid: Grid,
    observer: Pose,
    other_before: Pose,
    other_after: Pose,
    b: Behaviour,
    previous: tuple[float, float],
) -> tuple[float, float]:
    """h: the other's state (c_hat, a_hat) toward the observer, from its move over one tick."""
    err = _squared_error(grid, observer, other_before, other_after, b)
    best = float(err.min())
    if best + _TIE >= _L_SATURATION_SQ:
        # Nothing explains the move (every L = 0): all saturated candidates tie.
        return grid.nearest_tie(err >= _L_SATURATION_SQ - _TIE, previous)
    hits = np.flatnonzero(err <= best + _TIE)
    if hits.size == 1:
        i, j = divmod(int(hits[0]), grid.values.size)
        return float(grid.values[i]), float(grid.values[j])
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
