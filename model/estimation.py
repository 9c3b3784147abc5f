"""Estimation h (paper Eq. 1-2, docs/MODEL.md): the grid state whose f best explains a move.

    s_hat = argmax_s L(s),  L = 1 - l(f(x, s) - Delta_2 x),  l = min(1, |e| / (2 sqrt 3))

`e` is the difference between the predicted and the observed change of x = (r, theta_obs,
theta_other), each component divided by the largest change one tick can make, so that
metres and radians weigh alike.

Two variants (`EstimatorConfig.method`, docs/MODEL.md):

* ``one-step``, the paper's: the argmax of L for the last tick's move alone.
* ``window``: the argmax of L summed over the recent ticks, weighted by exp(-age / window),
  i.e. the state that best explains the last ~window seconds of motion, assuming it held
  over them. Keyboard motion (all-or-nothing speed, a fixed turn rate) explains one tick
  of f's continuous motion badly; over a few ticks its mean does better.
* ``held`` (the default): the same window with the squared error |e|^2 (saturated where L
  is 0) in place of the bounded |e|. A sum of |e| is least at the window's *median* move,
  which for held keys (walk at full speed or stand, turn at full rate or not) is one of
  the two extremes, so the estimate jumps between them; a sum of |e|^2 is least at the
  *mean* move, the share of the window a key was held: a Gaussian likelihood of the
  window's moves. On f's own smooth motion every tick's error is small near the truth
  and both sums pick the same state.

Because control alone translates and acceptance alone turns (model/behaviour.py), the
position part of f depends on c only and the turn on a only: the per-tick error is a
41-vector in c plus one 41 x 41 term, computed with a few array operations.
Ties go to the candidate nearest the previous estimate.
"""

from __future__ import annotations

import math

import numpy as np

from model.behaviour import social_gradient
from model.geometry import Pose, relative, wrap
from model.params import DT, Behaviour, EstimatorConfig

_L_SATURATION_SQ = 12.0  # (2 sqrt 3)^2: beyond this every candidate has L = 0
_L_SCALE = 1.0 / (2.0 * math.sqrt(3.0))
_TIE = 1e-9  # candidates whose loss is within this of the best are ties


class Grid:
    """Candidate states: C varies along axis 0, A along axis 1."""

    def __init__(self, cfg: EstimatorConfig):
        n = cfg.n_per_axis
        self.values = np.linspace(-1.0, 1.0, n)
        self.c = self.values[:, None]
        self.a = self.values[None, :]
        self.resolution = cfg.resolution
        # Work array of the search, reused every tick (one Grid per agent: not shared).
        self.scratch = np.empty((n, n))
        self.sat = np.empty((3, n))
        self.scratch_ties = np.empty((n, n))

    def nearest_tie(self, mask: np.ndarray, previous: tuple[float, float]) -> tuple[float, float]:
        # Squared distances to `previous` along each axis; the grid's is their outer sum.
        dc = self.values - previous[0]
        da = self.values - previous[1]
        d2 = self.scratch_ties
        np.add((dc * dc)[:, None], (da * da)[None, :], out=d2)
        d2[~mask] = np.inf
        i, j = divmod(int(d2.argmin()), self.values.size)
        return float(self.values[i]), float(self.values[j])

    def best(self, loss: np.ndarray, previous: tuple[float, float], saturated: float | None = None) -> tuple[float, float]:
        """The candidate of least loss; ties to the one nearest `previous`."""
        k = int(loss.argmin())
        lo = float(loss.flat[k])
        if saturated is not None and lo + _TIE >= saturated:
            # Nothing explains the move (every L = 0): all saturated candidates tie.
            return self.nearest_tie(loss >= saturated - _TIE, previous)
        mask = loss <= lo + _TIE
        if np.count_nonzero(mask) == 1:
            i, j = divmod(k, self.values.size)
            return float(self.values[i]), float(self.values[j])
        return self.nearest_tie(mask, previous)


def likelihood(grid: Grid, observer: Pose, other_before: Pose, other_after: Pose, b: Behaviour) -> np.ndarray:
    """L for every candidate (shape of the grid): how well f(x, s) reproduces the move."""
    err = _squared_error(grid, observer, other_before, other_after, b)
    out: np.ndarray = 1.0 - np.sqrt(np.minimum(err, _L_SATURATION_SQ)) * _L_SCALE
    return out


def _squared_error(grid: Grid, observer: Pose, before: Pose, after: Pose, b: Behaviour) -> np.ndarray:
    """|e|^2 for every candidate, written into the grid's scratch array (the hot path).

    The robot runs this every tick, so it is written for few array operations (each costs
    about a microsecond on 41 values, as much as the arithmetic): the candidate's step is
    taken in the frame (u, n) of `social_gradient`, where the position before is (-r, 0),
    and angles are measured from u, so one wrapped scalar stands for each world yaw.
    """
    # The other is the acting agent: its gradient is taken toward the observer.
    gr = social_gradient(before, observer, b)
    c = grid.values
    step = b.max_speed * DT
    # The three saturations at once: along u and n (a function of c), the turn (of a).
    sat = grid.sat
    np.multiply(np.array((b.speed_gain * gr.g1r, b.speed_gain * gr.g1t, b.turn_gain * gr.y2))[:, None], c, out=sat)
    np.tanh(sat, out=sat)
    f_r, f_t, turn = sat
    f_t *= np.sqrt(1.0 - f_r * f_r)  # sideways gets what speed is left (behaviour.saturate)
    r = math.hypot(before.x - observer.x, before.y - observer.y)
    q_u = step * f_r - r  # the candidate's place after its step, seen from the observer, in (u, n)
    q_n = step * f_t
    seen = relative(observer, after)
    r0 = max(r, 1e-6)
    phi_u = math.atan2(gr.uy, gr.ux)
    along = np.arctan2(q_n, q_u)  # the bearing observer -> candidate, from u
    e_pos = np.hypot(q_u, q_n)
    e_pos -= seen.r
    e_pos *= 1.0 / step
    np.square(e_pos, out=e_pos)
    # theta_ij: |wrap(bearing - yaw_observer)|, the bearing being along + phi_u.
    e_pos += np.square((_abs_wrap(along + wrap(phi_u - observer.yaw)) - seen.theta_ij) * (r0 / step))
    # theta_ji: |wrap(bearing + pi - yaw')| = |wrap(along - beta)| with the candidate's
    # yaw' turned by a, beta = wrap(yaw' - pi - phi_u); both in [-pi, pi], in range for _abs_wrap.
    # The turn's scale k is folded in first: k |wrap(x)| = k pi - ||k x| - k pi| for k > 0.
    k = 1.0 / (b.turn_rate * DT + step / r0)
    beta = turn * (b.turn_rate * DT)
    beta += before.yaw - phi_u
    np.mod(beta, 2.0 * np.pi, out=beta)  # wrap(x - pi) = (x mod 2 pi) - pi
    beta -= np.pi
    beta *= k
    along *= k
    out = grid.scratch
    np.subtract(along[:, None], beta[None, :], out=out)
    np.abs(out, out=out)
    out -= k * np.pi
    np.abs(out, out=out)
    np.subtract(k * (np.pi - seen.theta_ji), out, out=out)
    np.square(out, out=out)
    out += e_pos[:, None]
    return out


def _abs_wrap(d: np.ndarray) -> np.ndarray:
    """|wrap(d)| for d in [-2 pi, 2 pi], in place: pi - ||d| - pi| needs no modulo."""
    np.abs(d, out=d)
    d -= np.pi
    np.abs(d, out=d)
    np.subtract(np.pi, d, out=d)
    return d


def estimate(
    grid: Grid,
    observer: Pose,
    other_before: Pose,
    other_after: Pose,
    b: Behaviour,
    previous: tuple[float, float],
) -> tuple[float, float]:
    """h, the paper's one-step form: the other's state (c_hat, a_hat) from its move over one tick."""
    err = _squared_error(grid, observer, other_before, other_after, b)
    return grid.best(err, previous, saturated=_L_SATURATION_SQ)


class Estimator:
    """h as an agent runs it every tick: the paper's one-step form or the windowed one."""

    def __init__(self, cfg: EstimatorConfig, observed: Behaviour):
        self.cfg = cfg
        self.observed = observed
        self.grid = Grid(cfg)
        self.windowed = cfg.method != "one-step"
        self.squared = cfg.method == "held"
        self.decay = math.exp(-DT / cfg.window_s) if self.windowed else 0.0
        self.loss = np.zeros_like(self.grid.scratch)
        self.est: tuple[float, float] = (0.0, 0.0)

    def reset(self) -> None:
        # Before any observation the estimate is neutral: ties then go toward (0, 0).
        self.loss.fill(0.0)
        self.est = (0.0, 0.0)

    def update(self, observer: Pose, other_before: Pose, other_after: Pose) -> tuple[float, float]:
        if not self.windowed:
            self.est = estimate(self.grid, observer, other_before, other_after, self.observed, self.est)
            return self.est
        err = _squared_error(self.grid, observer, other_before, other_after, self.observed)
        # The paper's bounded per-tick loss l = 1 - L (or its square), summed with exponential forgetting.
        np.minimum(err, _L_SATURATION_SQ, out=err)
        if not self.squared:
            np.sqrt(err, out=err)
        self.loss *= self.decay
        self.loss += err
        self.est = self.grid.best(self.loss, self.est)
        return self.est


def estimate_naive(
    grid: Grid,
    observer: Pose,
    other_before: Pose,
    other_after: Pose,
    b: Behaviour,
    previous: tuple[float, float],
) -> tuple[float, float]:
    """The same one-step search as a plain Python loop over candidates: the benchmark's baseline."""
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
