"""The participant's unlogged perception error, for the fit (docs/FIT.md, "Tried since").

The simulated participant estimates the robot's acceptance from the robot's poses as it
perceives them, each with an Ornstein-Uhlenbeck error (model/participant.py `perceive`:
sd `perceive_pos_sd` in x and y, `perceive_yaw_sd_deg` in yaw, correlation time
`perceive_tau`). The log records the robot's true poses, so the estimate the participant
acted on is not in it. This module draws that error with the model's own process, re-runs
the participant's estimator h on the perturbed poses, and returns one acceptance series per
draw: an ensemble over what the log does not record, to average the fit's state or its
likelihood over (both measured, neither on by default).
"""

from __future__ import annotations

import math

import numpy as np

from model.estimation import Estimator
from model.geometry import Pose, wrap
from model.params import DT, EstimatorConfig, ParticipantConfig


def perception_errors(cfg: ParticipantConfig, n: int, draws: int, rng: np.random.Generator) -> np.ndarray:
    """(draws, n, 3) errors dx, dy, dyaw per row: the stationary OU process of `perceive`."""
    sd = np.array([cfg.perceive_pos_sd, cfg.perceive_pos_sd, math.radians(cfg.perceive_yaw_sd_deg)])
    keep = math.exp(-DT / cfg.perceive_tau)
    z = rng.standard_normal((draws, max(n, 1), 3)) * sd
    err = np.empty_like(z)
    err[:, 0] = z[:, 0]  # started in its stationary distribution
    for t in range(1, z.shape[1]):
        err[:, t] = keep * err[:, t - 1] + math.sqrt(1.0 - keep * keep) * z[:, t]
    return err[:, :n]


def perceived_acceptance(est_obs: np.ndarray, n: int, cfg: ParticipantConfig, errors: np.ndarray) -> np.ndarray:
    """(draws, n): per row, the robot's acceptance as the participant's h estimates it from the
    logged poses `est_obs` (rows of experiments/fitting/fit.py `TrialSeries.est_obs`) plus each draw of
    `errors`. The robot seen at row t was logged at row t-1 and perceived then; the pose it
    was seen at before, one tick earlier. With zero errors this is the fit's own `est_a`."""
    est_cfg = cfg.estimator if isinstance(cfg.estimator, EstimatorConfig) else EstimatorConfig()
    rows = est_obs[:, 0].astype(int)
    # Each row carries the estimate of its last update (0 before the first, h's neutral start).
    last = np.searchsorted(rows, np.arange(n), side="right") - 1
    out = np.zeros((len(errors), n))
    for m, err in enumerate(errors):
        est = Estimator(est_cfg, cfg.observed)
        vals = np.empty(len(rows))
        for i, (t, mx, my, myaw, bx, by, byaw, sx, sy, syaw) in enumerate(est_obs):
            eb, es = err[max(int(t) - 2, 0)], err[int(t) - 1]
            before = Pose(bx + eb[0], by + eb[1], wrap(byaw + eb[2]))
            seen = Pose(sx + es[0], sy + es[1], wrap(syaw + es[2]))
            vals[i] = est.update(Pose(mx, my, myaw), before, seen)[1]
        out[m] = np.where(last >= 0, vals[np.maximum(last, 0)] if len(vals) else 0.0, 0.0)
    return out
