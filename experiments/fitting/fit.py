"""Fitting a participant's baseline state c0 and consideration psi to one logged trial.

docs/FIT.md gives the method and why. In short: the simulated participant's model
(model/participant.py) with the logged robot poses as what it saw turns (psi, c0) into
the heading it wanted at every tick of a pole task; the heading it turned to (the logged
yaw) differs from that by an observation error, a von Mises with a uniform outlier share.
The posterior is computed on a grid over (psi, c0) (a flat prior over the box), with the
participant's clearance r0 (population prior) and the error's concentration marginalised
over grids of their own, and the log-likelihood tempered for the residuals'
autocorrelation. a0 does not enter the participant's motion
(a keyboard avatar has no channel for acceptance) and is not fitted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from experiments.data.schema import split_events
from experiments.fitting.fit_clearance import _clear_shifts, _reachable, side_offsets
from experiments.fitting.fit_view import Viewer
from model.estimation import Estimator
from model.geometry import Pose, facing
from model.params import DT, Behaviour, EstimatorConfig, FieldConfig, ParticipantConfig, PopulationConfig, Spread
from model.tasks import OBJECT, kind_of

#: The grid of the posterior: psi per tick and c0 (the population's psi lies in [-0.05, 0]).
PSI_GRID = np.round(np.arange(-0.07, 0.0201, 0.002), 6)
C0_GRID = np.round(np.arange(-0.95, 0.9501, 0.05), 6)
#: Concentrations of the heading error (SD about 18 deg down to 1 deg), marginalised.
KAPPA_GRID = np.array([10.0, 30.0, 100.0, 300.0, 1000.0])
#: The participant's clearance r0 (m), marginalised with the population's prior (docs/FIT.md).
CLEAR_GRID = np.round(np.arange(0.7, 1.5001, 0.1), 6)
OUTLIER = 0.05  # share of ticks the model does not explain (a uniform heading)
HEADING_BINS = 720  # the clearance rule's table: 0.5 deg


@dataclass(frozen=True)
class FitSettings:
    """The participant's parameters that are held at their population centres (docs/MODEL.md);
    its clearance (`behaviour.personal_distance`) is not held but marginalised on CLEAR_GRID."""

    participant: ParticipantConfig = ParticipantConfig()
    field: FieldConfig = FieldConfig()
    #: Multiplies the AR(1)-tempered log-likelihood: set so that 90 % intervals cover c0 in
    #: 89 % of the 54 trials of the tuning seed 1001 (docs/FIT.md); measured on other seeds.
    temperature: float = 0.15
    #: The clearance's prior: the population's (docs/MODEL.md), a normal clipped to its range.
    clearance_prior: Spread = PopulationConfig().clearance
    #: Draws of the participant's unlogged perception error the state is averaged over
    #: (experiments/fitting/fit_perception.py, docs/FIT.md); 0: the state from the logged poses only.
    perception_draws: int = 0
    #: What is averaged over the draws: the state ("state") or the tempered likelihood of
    #: each draw's state ("likelihood": a Monte Carlo marginal over the error, draws times the cost).
    perception_average: str = "state"
    perception_seed: int = 0  # the draws' generator: a fit is reproducible


def clearance_prior(spread: Spread, grid: np.ndarray | None = None) -> np.ndarray:
    """The clipped normal's mass per grid value (default CLEAR_GRID): each value takes the
    half-way cells around it, the ends also the tails beyond (where the clip puts them)."""
    from scipy.stats import norm

    grid = CLEAR_GRID if grid is None else grid

    edges = np.concatenate([[-np.inf], (grid[1:] + grid[:-1]) / 2, [np.inf]])
    if spread.sd == 0:
        mass = np.diff((edges >= spread.mean).astype(float))
    else:
        mass = np.diff(norm.cdf(edges, spread.mean, spread.sd))
    if mass.sum() <= 0:
        raise ValueError(f"the clearance prior {spread} puts no mass on the grid {grid[0]}-{grid[-1]} m")
    return mass / mass.sum()


@dataclass
class TrialSeries:
    """What the likelihood needs from one trial, computed once from the log."""

    est_a: np.ndarray  # per row: the robot's acceptance as the participant estimates it
    update: np.ndarray  # bool per row: g runs at this row (pole task, a seen move)
    lik: np.ndarray  # bool per row: the row's heading enters the likelihood
    goal: np.ndarray  # (n, 2) unit vector to the target
    grad: np.ndarray  # (clearance, n, 4): g1r, g1t, ux, uy of f's control term (zero when no robot)
    yaw_prev: np.ndarray
    yaw_obs: np.ndarray
    #: (side, clearance, scored rows, HEADING_BINS): the clearance rule's turn per heading bin, as an
    #: index into the participant's search offsets for the side it passes on (fit_clearance.side_offsets: none
    #: chosen, left, right; 0: the heading is kept)
    clear_shift: np.ndarray
    seen_v: list[tuple[float, ...]]  # per scored row: robot relative x, y, its seen velocity, the participant's x, y
    #: per estimator update (row order): the row t and the poses h saw, me, robot before, robot
    #: now (x, y, yaw each); what experiments/fitting/fit_perception.py re-runs with perception errors
    est_obs: np.ndarray | None = None
    relax: np.ndarray | None = None  # bool per row: out of view in a pole task, its state relaxes to the baseline
    #: bool per row: the side it passes the robot on is forgotten here (a task start; the robot beyond the onset)
    side_reset: np.ndarray | None = None


def _wrap(a: np.ndarray | float) -> Any:
    a = np.asarray(a)
    return a - (2 * np.pi) * np.rint(a / (2 * np.pi))


def series(rows: pd.DataFrame, settings: FitSettings = FitSettings()) -> TrialSeries:
    """One trial's rows (phase `trial`, tick order) as the arrays the likelihood reads.

    Row t: the participant stood at row t-1's pose, saw the robot at rows t-1 (and t-2),
    and turned to row t's yaw; the first row of a task and a row after a pause see a
    robot that jumped home, so they update nothing and are not scored.
    """
    from model.behaviour import social_gradient

    cfg = settings.participant
    b: Behaviour = cfg.behaviour
    field = settings.field
    est = Estimator(cfg.estimator if isinstance(cfg.estimator, EstimatorConfig) else EstimatorConfig(), cfg.observed)
    px, py, pyaw = (rows[c].to_numpy(float) for c in ("px", "py", "p_yaw"))
    rx, ry, ryaw = (rows[c].to_numpy(float) for c in ("rx", "ry", "r_yaw"))
    tx, ty = rows["target_x"].to_numpy(float), rows["target_y"].to_numpy(float)
    tasks = rows["task"].to_numpy(int)
    objects = rows["target"].map(lambda t: kind_of(t) is OBJECT).to_numpy(bool)
    events = [set(split_events(str(e))) for e in rows["event"]]
    n = len(rows)
    clears = CLEAR_GRID
    out = TrialSeries(np.zeros(n), np.zeros(n, bool), np.zeros(n, bool), np.zeros((n, 2)), np.zeros((len(clears), n, 4)), pyaw.copy(), pyaw.copy(),
                      np.zeros((0, 0, 0), np.uint8), [], relax=np.zeros(n, bool), side_reset=np.zeros(n, bool))  # fmt: skip
    behaviours = [b.model_copy(update={"personal_distance": float(r0), "min_distance": min(b.min_distance, float(r0))}) for r0 in clears]
    bins = -np.pi + (np.arange(HEADING_BINS) + 0.5) * (2 * np.pi / HEADING_BINS)
    # Where it looked: the page's view (mouse-look) as logged; a log without it, the body's yaw.
    face = rows["p_face_yaw"].to_numpy(float) if "p_face_yaw" in rows else pyaw
    face = np.where(np.isnan(face), pyaw, face)
    viewer = Viewer(cfg)
    prev: Pose | None = None  # the robot's logged pose one row earlier, in this task
    obs: list[tuple[float, ...]] = []
    onset = b.onset_distance if b.onset_distance is not None else math.inf
    for t in range(1, n):
        if "task_start" in events[t] or "resumed" in events[t] or tasks[t] != tasks[t - 1] or math.isnan(rx[t - 1]):
            viewer.new_task()
            prev = None
            out.side_reset[t] = True
            out.est_a[t] = est.est[1]
            continue
        me = Pose(px[t - 1], py[t - 1], pyaw[t - 1])
        now = Pose(rx[t - 1], ry[t - 1], ryaw[t - 1])
        if prev is None:  # the robot's home pose at the task start, facing the participant, seen (or not) on the task's first tick
            home = field.home
            j = max(t - 2, 0)
            prev = Pose(home[0], home[1], facing(home, (px[j], py[j])))
            viewer.look(Pose(px[j], py[j], pyaw[j]), float(face[j]), prev, prev)
        sight = viewer.look(me, float(face[t - 1]), prev, now)
        prev = now
        if sight.move is not None:
            est.update(me, *sight.move)
            obs.append((t, *me, *sight.move[0], *sight.move[1]))
        out.est_a[t] = est.est[1]
        if objects[t]:
            continue
        out.update[t] = sight.move is not None
        out.relax[t] = sight.unseen
        robot = sight.robot
        dx, dy = tx[t] - me.x, ty[t] - me.y
        d = math.hypot(dx, dy)
        if d < 1e-9 or robot is None:
            continue  # no robot in mind: the heading says nothing of psi or c0
        rxr, ryr = robot.x - me.x, robot.y - me.y
        if math.hypot(rxr, ryr) >= onset:
            out.side_reset[t] = True
            continue  # beyond the onset the robot does not count: the row says nothing of psi or c0
        out.goal[t] = (dx / d, dy / d)
        for j, bj in enumerate(behaviours):
            g = social_gradient(me, robot, bj)
            out.grad[j, t] = (g.g1r, g.g1t, g.ux, g.uy)
        out.yaw_prev[t] = me.yaw
        out.lik[t] = True
        out.seen_v.append((rxr, ryr, *sight.velocity, me.x, me.y))
    out.est_obs = np.array(obs, float).reshape(-1, 10)
    idx = np.flatnonzero(out.lik)
    reach = _reachable(bins, out.goal[idx], out.grad[:, idx], cfg.goal_weight_pole, cfg.social_gain)
    walls = (field.width / 2 - field.wall_margin, field.height / 2 - field.wall_margin)
    out.clear_shift = np.stack([_clear_shifts(bins, out.seen_v, field.walk_speed, clears, reach, o, walls) for o in side_offsets()])
    return out


def _states(s: TrialSeries, psi: np.ndarray, c0: np.ndarray, pull: float, est_a: np.ndarray | None = None) -> np.ndarray:
    """c per scored row for every (psi, c0) of the grid: model/update.py `consider_bounded`
    vectorised, driven by `est_a` (default: the estimate from the logged robot poses)."""
    est_a = s.est_a if est_a is None else est_a
    P, C = np.meshgrid(psi, c0, indexing="ij")
    u_base = np.arctanh(C)
    c = C.copy()
    out = np.empty((int(s.lik.sum()), *P.shape))
    k = 0
    relax = s.relax if s.relax is not None else np.zeros(len(s.update), bool)
    for t in range(len(s.update)):
        if s.update[t]:
            u = np.arctanh(np.clip(c, -0.999999, 0.999999))
            u += P * (est_a[t] - c) + pull * (u_base - u)
            c = np.tanh(u)
        elif relax[t]:
            u = np.arctanh(np.clip(c, -0.999999, 0.999999))
            c = np.tanh(u + pull * (u_base - u))
        if s.lik[t]:
            out[k] = c
            k += 1
    return out


def _acceptance_draws(s: TrialSeries, settings: FitSettings) -> np.ndarray:
    """(draws, rows): the participant's estimate of the robot per draw of its perception error."""
    from experiments.fitting.fit_perception import perceived_acceptance, perception_errors

    assert s.est_obs is not None
    n = len(s.update)
    errors = perception_errors(settings.participant, n, settings.perception_draws, np.random.default_rng(settings.perception_seed))
    return perceived_acceptance(s.est_obs, n, settings.participant, errors)


def expected_states(s: TrialSeries, settings: FitSettings, pull: float) -> np.ndarray:
    """The state per scored row and grid point averaged over `settings.perception_draws`
    draws of the participant's perception error (its estimate of the robot differs per draw)."""
    draws = _acceptance_draws(s, settings)
    c = _states(s, PSI_GRID, C0_GRID, pull, draws[0])
    for est_a in draws[1:]:
        c += _states(s, PSI_GRID, C0_GRID, pull, est_a)
    return c / len(draws)


def residuals(s: TrialSeries, c: np.ndarray, settings: FitSettings, clearance: int) -> np.ndarray:
    """Observed minus predicted yaw, per scored row and grid point: shape (rows, *grid),
    for the clearance CLEAR_GRID[clearance]."""
    cfg = settings.participant
    idx = np.flatnonzero(s.lik)
    gx, gy = s.goal[idx, 0], s.goal[idx, 1]
    g1r, g1t, ux, uy = (s.grad[clearance, idx, i] for i in range(4))
    shape = (-1,) + (1,) * (c.ndim - 1)
    K = cfg.social_gain
    w = cfg.goal_weight_pole
    vx = w * gx.reshape(shape) + K * c * (g1r * ux - g1t * uy).reshape(shape)
    vy = w * gy.reshape(shape) + K * c * (g1r * uy + g1t * ux).reshape(shape)
    heading = np.arctan2(vy, vx)
    heading += _cleared(s, heading, idx, clearance)
    yaw_prev = s.yaw_prev[idx].reshape(shape)
    err = _wrap(heading - yaw_prev)
    step = settings.field.turn_speed * DT
    turn = np.where(np.abs(err) > math.radians(cfg.deadband_deg), np.clip(err, -step, step), 0.0)
    return _wrap(s.yaw_obs[idx].reshape(shape) - (yaw_prev + turn))


def _cleared(s: TrialSeries, heading: np.ndarray, idx: np.ndarray, clearance: int) -> np.ndarray:
    """The clearance rule's turn per scored row and grid point (model/participant.py `_keep_clear`):
    row by row, since the side a grid point's participant passes on is kept from row to row."""
    offs = side_offsets()
    shifts = s.clear_shift[:, clearance]
    n = shifts.shape[-1]
    b = ((heading + np.pi) / (2 * np.pi) * n).astype(int) % n
    resets = np.cumsum(s.side_reset) if s.side_reset is not None else np.zeros(len(s.lik), int)
    side = np.zeros(heading.shape[1:], np.int8)
    out = np.empty_like(heading)
    for k, t in enumerate(idx):
        if k > 0 and resets[t] != resets[idx[k - 1]]:
            side[...] = 0
        bk = b[k]
        turn = np.where(side == 0, offs[0][shifts[0, k][bk]], np.where(side > 0, offs[1][shifts[1, k][bk]], offs[2][shifts[2, k][bk]]))
        side = np.where(turn != 0.0, np.sign(turn), side).astype(np.int8)
        out[k] = turn
    return out


def _vm_loglik(e: np.ndarray) -> np.ndarray:
    """Per kappa of KAPPA_GRID, the summed log-likelihood of residuals e: shape (kappa, *grid)."""
    from scipy.special import i0e

    out = []
    cos_m1 = np.cos(e) - 1.0
    for kappa in KAPPA_GRID:
        # The VM density exp(kappa (cos e - 1)) / (2 pi i0e(kappa)), i0e being exp(-kappa) I0(kappa).
        dens = (1.0 - OUTLIER) / (2 * np.pi * i0e(kappa)) * np.exp(kappa * cos_m1) + OUTLIER / (2 * np.pi)
        out.append(np.log(dens).sum(axis=0))
    return np.stack(out)


def _ar1_factor(e: np.ndarray) -> float:
    """n_eff / n of an AR(1) series with the residuals' lag-1 autocorrelation."""
    if e.size < 3 or np.std(e) < 1e-12:
        return 1.0
    rho = float(np.corrcoef(e[:-1], e[1:])[0, 1])
    rho = min(max(rho, 0.0), 0.99)
    return (1 - rho) / (1 + rho)


@dataclass
class TrialFit:
    psi: float
    psi_lo: float
    psi_hi: float
    c0: float
    c0_lo: float
    c0_hi: float
    psi_map: float
    c0_map: float
    kappa: float
    n_ticks: int
    temper: float
    psi_at_edge: bool
    c0_at_edge: bool
    posterior: np.ndarray  # (psi, c0) on PSI_GRID x C0_GRID
    loglik: np.ndarray  # (kappa, clearance, psi, c0), untempered
    clearance: float = math.nan  # posterior mean of the clearance r0 (m)
    joint: np.ndarray | None = None  # (clearance, psi, c0): the posterior with the clearance


def _interval(grid: np.ndarray, mass: np.ndarray, lo: float = 0.05, hi: float = 0.95) -> tuple[float, float, float]:
    cdf = np.cumsum(mass)
    cdf /= cdf[-1]
    return float(np.interp(lo, cdf, grid)), float(np.sum(grid * mass) / mass.sum()), float(np.interp(hi, cdf, grid))


def summarise(ll: np.ndarray, factor: float, n: int, log_prior_clear: np.ndarray | None = None) -> TrialFit:
    """The posterior from the summed log-likelihood grid (kappa, clearance, psi, c0),
    tempered by `factor`; the clearance's prior (log, per CLEAR_GRID value) is not tempered."""
    lt = ll * factor
    if log_prior_clear is not None:
        lt = lt + log_prior_clear[None, :, None, None]
    kb = int(np.unravel_index(np.argmax(lt), lt.shape)[0])
    lt = lt - lt.max()
    joint = np.exp(lt).sum(axis=0)  # flat prior over the box and over log kappa
    joint /= joint.sum()
    post = joint.sum(axis=0)
    clear_post = joint.sum(axis=(1, 2))
    psi_lo, psi_mean, psi_hi = _interval(PSI_GRID, post.sum(axis=1))
    c_lo, c_mean, c_hi = _interval(C0_GRID, post.sum(axis=0))
    i, j = np.unravel_index(np.argmax(post), post.shape)
    edge = lambda m: bool(m[0] + m[-1] > 0.05)  # noqa: E731
    return TrialFit(
        psi_mean, psi_lo, psi_hi, c_mean, c_lo, c_hi, float(PSI_GRID[i]), float(C0_GRID[j]), float(KAPPA_GRID[kb]),
        n, factor, edge(post.sum(axis=1)), edge(post.sum(axis=0)), post, ll,
        float(np.sum(CLEAR_GRID[: len(clear_post)] * clear_post)), joint,
    )  # fmt: skip


def fit_trial(rows: pd.DataFrame, settings: FitSettings = FitSettings()) -> TrialFit:
    s = series(rows, settings)
    n = int(s.lik.sum())
    if n < 10:
        raise ValueError(f"only {n} scored ticks near the robot in pole tasks: too few to fit")
    pull = settings.participant.baseline_rate * DT
    if settings.perception_average not in ("state", "likelihood"):
        raise ValueError(f"perception_average is 'state' or 'likelihood', not {settings.perception_average!r}")
    mean_state = settings.perception_draws > 0 and settings.perception_average == "state"
    c = expected_states(s, settings, pull) if mean_state else _states(s, PSI_GRID, C0_GRID, pull)
    ll = _loglik(s, c, settings)
    _, jc, ib, jb = np.unravel_index(np.argmax(ll), ll.shape)
    factor = _ar1_factor(residuals(s, c[:, ib : ib + 1, jb : jb + 1], settings, int(jc))[:, 0, 0]) * settings.temperature
    if settings.perception_draws > 0 and settings.perception_average == "likelihood":
        from scipy.special import logsumexp

        tempered = [factor * _loglik(s, _states(s, PSI_GRID, C0_GRID, pull, a), settings) for a in _acceptance_draws(s, settings)]
        ll = (logsumexp(np.stack(tempered), axis=0) - math.log(len(tempered))) / factor  # untempered again for summarise
    with np.errstate(divide="ignore"):
        log_prior = np.log(clearance_prior(settings.clearance_prior))
    return summarise(ll, factor, n, log_prior)


def _loglik(s: TrialSeries, c: np.ndarray, settings: FitSettings) -> np.ndarray:
    """(kappa, clearance, psi, c0): the summed log-likelihood of the states c."""
    return np.stack([_vm_loglik(residuals(s, c, settings, j)) for j in range(len(CLEAR_GRID))], axis=1)


def profile(fit: TrialFit) -> dict[str, np.ndarray]:
    """The log posterior's profile of each parameter (maximised over the other)."""
    lp = np.log(np.maximum(fit.posterior, 1e-300))
    return {"psi": lp.max(axis=1) - lp.max(), "c0": lp.max(axis=0) - lp.max()}


def _fit_one(job: tuple[dict[str, Any], pd.DataFrame, FitSettings]) -> tuple[dict[str, Any], TrialFit | None]:
    base, rows, settings = job
    try:
        f = fit_trial(rows, settings)
    except ValueError as e:
        return {**base, "note": str(e)}, None
    return {
        **base, "psi": f.psi, "psi_lo90": f.psi_lo, "psi_hi90": f.psi_hi, "psi_map": f.psi_map,
        "c0": f.c0, "c0_lo90": f.c0_lo, "c0_hi90": f.c0_hi, "c0_map": f.c0_map,
        "clearance": f.clearance, "kappa": f.kappa, "n_ticks": f.n_ticks, "temper": f.temper,
        "psi_at_edge": f.psi_at_edge, "c0_at_edge": f.c0_at_edge, "note": "",
    }, f  # fmt: skip


def fit_export(
    samples: pd.DataFrame, trials: pd.DataFrame, settings: FitSettings = FitSettings(), progress: bool = False, workers: int = 1
) -> tuple[pd.DataFrame, dict[tuple[str, int], TrialFit]]:
    """One row per trial with trial rows: estimates, 90 % intervals and diagnostics."""
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    rows = samples[samples["phase"] == "trial"]
    groups = {k: g.sort_values("tick", kind="stable") for k, g in rows.groupby(["participant_id", "trial"], sort=False)}
    jobs = []
    for t in trials.itertuples(index=False):
        g = groups.get((t.participant_id, t.trial))
        if g is not None and not g.empty:
            jobs.append(({"participant_id": t.participant_id, "trial": int(t.trial), "condition": t.condition}, g, settings))
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(min(workers, len(jobs))) as pool:
            done = list(tqdm(pool.map(_fit_one, jobs), total=len(jobs), desc="fitted trials", disable=not progress))
    else:
        done = [_fit_one(j) for j in tqdm(jobs, desc="fitted trials", disable=not progress)]
    fits = {(r["participant_id"], r["trial"]): f for r, f in done if f is not None}
    columns = [
        "participant_id",
        "trial",
        "condition",
        "psi",
        "psi_lo90",
        "psi_hi90",
        "psi_map",
        "c0",
        "c0_lo90",
        "c0_hi90",
        "c0_map",
        "clearance",
        "kappa",
        "n_ticks",
        "temper",
        "psi_at_edge",
        "c0_at_edge",
        "note",
    ]
    return pd.DataFrame([r for r, _ in done], columns=columns), fits
