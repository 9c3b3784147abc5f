"""Hierarchical regression of a_void on the movement index (docs/DATA.md, Statistics, paper Eq. 8-10).

For trial i under condition c(i) and the m-th movement of that trial (m = the task's
number 1..10; object tasks leave gaps):

    beta0_i ~ Normal(mu0_c, sigma0)
    beta1_i ~ Normal(mu1_c, sigma1)
    a_im    ~ Normal(beta1_i * m + beta0_i, sigma2)

Weakly informative priors (a_void lies in [0, 1]; m in 1..10):

    mu0_c  ~ Normal(0.5, 0.5)    intercepts anywhere in the feasible range
    mu1_c  ~ Normal(0, 0.1)      a slope of +-0.2 per movement (2 SD) spans the whole range in 10 movements
    sigma0 ~ HalfNormal(0.5)
    sigma1 ~ HalfNormal(0.1)
    sigma2 ~ HalfNormal(0.5)

Optionally (H2's protocol check, docs/reproduction/README.md) the mean of a_im also gets
fixed effects of covariates, e.g. "first task of the trial" and "starts after an object
task", each with gamma ~ Normal(0, 0.5): mu1 is then the slope with those accounted for.

With ``participant_level`` (the repeated-measures variant, experiments/analysis/repeated.py) a
participant p(i)'s trials share an intercept u_p:

    beta0_i ~ Normal(mu0_c + u_p(i), sigma0),  u_p ~ Normal(0, sigma_p),  sigma_p ~ HalfNormal(0.5)

and trial order enters as the covariate ``order`` (the trial's number minus 1).

With ``spreads_by_condition`` each condition has its own sigma0_c, sigma1_c and sigma2_c
(same priors). The paper shares them; a condition whose trials are noisier than the others'
then borrows their smaller spreads, and its mu1 comes out too sure (docs/reproduction/POWER.md:
at learning rate 0, psi=0.001's P(mu1 > 0) spreads over seeds as if its posterior were about
half as wide as it should be).

Non-centred: beta0_i = mu0_c + sigma0 * z0_i, beta1_i = mu1_c + sigma1 * z1_i with
z ~ Normal(0, 1), which avoids the funnel when sigma1 is small (it is, for slopes).

Sampled with nutpie (default; compiled through numba, once per design in a process:
`compiled_model`) or PyMC's own NUTS. ``iter`` includes ``warmup``
(Stan's convention).
"""

from __future__ import annotations

import os
import time
import warnings
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from experiments.data.schema import InputError

PRIORS = {
    "mu0": ("Normal", 0.5, 0.5),
    "mu1": ("Normal", 0.0, 0.1),
    "sigma0": ("HalfNormal", 0.5),
    "sigma1": ("HalfNormal", 0.1),
    "sigma2": ("HalfNormal", 0.5),
    "gamma": ("Normal", 0.0, 0.5),
    "sigma_p": ("HalfNormal", 0.5),
}
SAMPLERS = ("nutpie", "pymc")


#: The repeated-measures model `hai analyze` reports beside the paper's (results.json
#: ``repeated.bayes``), as `fit`'s options; SBC calibrates the same model.
REPEATED: dict[str, Any] = {"covariates": ("order",), "participant_level": True, "spreads_by_condition": True}


def kept_variables(covariates: Sequence[str], participant_level: bool) -> list[str]:
    """The variables a fit keeps in its trace: the summarised ones, gamma and sigma_p when present."""
    return [*SUMMARISED] + (["gamma"] if covariates else []) + (["sigma_p"] if participant_level else [])


def target_accept(participant_level: bool) -> float:
    """NUTS's target acceptance rate: the samplers' default 0.8 for the paper's model (no
    divergences in its SBC); 0.95 with a participant level, whose SBC data sets diverged in
    15 of 60 fits at 0.8 and in 1 of 200 at 0.95 (sampling about twice as long)."""
    return 0.95 if participant_level else 0.8


M_GRID = np.arange(1, 11, dtype=float)


@dataclass
class BayesFit:
    conditions: list[str]
    summary: dict[str, dict[str, float]]  # results.json "bayes"
    mcmc: dict[str, Any]  # results.json "mcmc"
    #: per condition, over M_GRID: mean and 95 % band of mu0_c + mu1_c m, and the 95 %
    #: posterior predictive interval of a new trial's a_void at m
    curves: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    #: posterior draws of mu0, mu1: condition -> 1-D array (chains x draws flattened)
    draws: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)


def check_mcmc_settings(chains: int, iterations: int, warmup: int) -> None:
    if chains < 1:
        raise InputError(f"--chains must be at least 1, got {chains}")
    if warmup < 1:
        raise InputError(f"--warmup must be at least 1, got {warmup}")
    if warmup >= iterations:
        raise InputError(
            f"--warmup ({warmup}) must be smaller than --iter ({iterations}): --iter counts warm-up too "
            f"(Stan's convention), so {iterations} - {warmup} draws per chain would be kept"
        )


def _import_pymc():
    # ArviZ and PyMC announce refactors on import; they are not the user's problem.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import arviz as az
        import pymc as pm
    return az, pm


#: The parameters every fit summarises (a covariate fit adds gamma, a participant level sigma_p).
SUMMARISED = ("mu0", "mu1", "sigma0", "sigma1", "sigma2")
#: The model's variables with one value per trial or per participant (`_model`), by that dimension.
LABELLED_BY = {"z0": "trial", "z1": "trial", "zp": "participant"}


@dataclass(frozen=True)
class Design:
    """What a data set gives the model: the labels and options, which fix its shapes (and so the
    compiled model), and the arrays, which a compiled model takes as data (`nutpie`'s `with_data`)."""

    conditions: tuple[str, ...]
    trials: tuple[str, ...]
    people: tuple[str, ...] | None  # None: no participant level
    covariates: tuple[str, ...]
    spreads_by_condition: bool
    arrays: dict[str, np.ndarray]

    def key(self, var_names: Sequence[str]) -> tuple[Any, ...]:
        """What a compiled model keeping ``var_names`` is specific to. Not the number of rows: it
        takes arrays of any length (a seed of the power analysis drops a task or two that another
        keeps). The number of trials and people, and their labels only if a kept variable is
        labelled by them: the compiled model names its draws by the labels it was compiled with,
        and the power analysis's seeds have 54 trials each but not the same ones."""
        labelled = {LABELLED_BY[v] for v in var_names if v in LABELLED_BY}
        trials = self.trials if "trial" in labelled else len(self.trials)
        people = self.people if self.people is None or "participant" in labelled else len(self.people)
        return (self.conditions, trials, people, self.covariates, self.spreads_by_condition, tuple(var_names))


def design(
    data: pd.DataFrame,
    conditions: Sequence[str],
    covariates: Sequence[str] = (),
    participant_level: bool = False,
    spreads_by_condition: bool = False,
) -> Design:
    """``data`` columns: trial_id, condition, m, a_void (pole tasks only), the covariates, and
    participant_id with ``participant_level``."""
    trial_ids, trial_idx = np.unique(data["trial_id"].to_numpy(str), return_inverse=True)
    cond_of_trial = (
        data.groupby("trial_id", sort=True)["condition"].first().reindex(trial_ids).map({c: i for i, c in enumerate(conditions)})
    )
    if cond_of_trial.isna().any():
        raise ValueError("a trial has a condition not in `conditions`")
    arrays = {
        "y_obs": data["a_void"].to_numpy(dtype=float),
        "m": data["m"].to_numpy(dtype=float),
        "cond_of_trial": cond_of_trial.to_numpy(dtype=np.int64),
        "trial_of_obs": trial_idx.astype(np.int64),
    }
    people: tuple[str, ...] | None = None
    if participant_level:
        pid_of_trial = data.groupby("trial_id", sort=True)["participant_id"].first().reindex(trial_ids).to_numpy(str)
        labels, pi = np.unique(pid_of_trial, return_inverse=True)
        people = tuple(str(p) for p in labels)
        arrays["participant_of_trial"] = pi.astype(np.int64)
    if covariates:
        arrays["x"] = data[list(covariates)].to_numpy(dtype=float)
    return Design(tuple(conditions), tuple(str(t) for t in trial_ids), people, tuple(covariates), spreads_by_condition, arrays)


def build_model(
    data: pd.DataFrame,
    conditions: Sequence[str],
    covariates: Sequence[str] = (),
    participant_level: bool = False,
    spreads_by_condition: bool = False,
):
    """The PyMC model; ``data`` as for `design`."""
    return _model(design(data, conditions, covariates, participant_level, spreads_by_condition))


def _model(d: Design):
    """The PyMC model of a design. Every array is shared data (`pm.Data`), so that a compiled
    model can be refitted to another data set of the same design."""
    _, pm = _import_pymc()
    with pm.Model(coords={"condition": list(d.conditions), "trial": list(d.trials)}) as model:
        a = {name: pm.Data(name, value) for name, value in d.arrays.items()}
        ci, trial_idx = a["cond_of_trial"], a["trial_of_obs"]
        mu1 = pm.Normal("mu1", PRIORS["mu1"][1], PRIORS["mu1"][2], dims="condition")
        dims = {"dims": "condition"} if d.spreads_by_condition else {}
        sigma0 = pm.HalfNormal("sigma0", PRIORS["sigma0"][1], **dims)
        sigma1 = pm.HalfNormal("sigma1", PRIORS["sigma1"][1], **dims)
        sigma2 = pm.HalfNormal("sigma2", PRIORS["sigma2"][1], **dims)
        if d.spreads_by_condition:  # each trial's (and each observation's) condition picks its spread
            sigma0, sigma1, sigma2 = sigma0[ci], sigma1[ci], sigma2[ci][trial_idx]
        z0 = pm.Normal("z0", 0.0, 1.0, dims="trial")
        z1 = pm.Normal("z1", 0.0, 1.0, dims="trial")
        if d.people is None:
            mu0 = pm.Normal("mu0", PRIORS["mu0"][1], PRIORS["mu0"][2], dims="condition")
            beta0 = mu0[ci] + sigma0 * z0
        else:
            # The model: mu0 ~ prior, zp ~ N(0, 1) per participant, intercept mu0 + sigma_p zp.
            # The data fix each condition's intercept at the mean of *these* participants,
            # mu0 + sigma_p mean(zp), and leave the two parts free to trade: a ridge that the
            # sampler crawls along (2 chains x 350 draws: R-hat up to 1.12). The same model in
            # other coordinates: that sample intercept (free), the participants' deviations
            # from their own mean (zero-sum, as iid N(0, 1) less their mean) and that mean (the
            # mean of n standard normals: N(0, 1/sqrt(n))); mu0 is the sample intercept less
            # sigma_p times that mean, with its prior as a potential (a shift: unit Jacobian).
            model.add_coord("participant", list(d.people))
            sigma_p = pm.HalfNormal("sigma_p", PRIORS["sigma_p"][1])
            zp_dev = pm.ZeroSumNormal("zp_dev", sigma=1.0, dims="participant")
            zp_mean = pm.Normal("zp_mean", 0.0, 1.0 / np.sqrt(len(d.people)))
            sample_mu0 = pm.Flat("sample_mu0", dims="condition")
            mu0 = pm.Deterministic("mu0", sample_mu0 - sigma_p * zp_mean, dims="condition")
            pm.Potential("mu0_prior", pm.logp(pm.Normal.dist(PRIORS["mu0"][1], PRIORS["mu0"][2]), mu0).sum())
            pm.Deterministic("zp", zp_dev + zp_mean, dims="participant")
            beta0 = sample_mu0[ci] + sigma0 * z0 + sigma_p * zp_dev[a["participant_of_trial"]]
        beta1 = mu1[ci] + sigma1 * z1
        mean = beta1[trial_idx] * a["m"] + beta0[trial_idx]
        if d.covariates:
            gamma = pm.Normal("gamma", PRIORS["gamma"][1], PRIORS["gamma"][2], shape=len(d.covariates))
            mean = mean + pm.math.dot(a["x"], gamma)
        pm.Normal("a_void", mean, sigma2, observed=a["y_obs"])
    return model


#: Compiled models of this process, by `Design.key`: numba's compilation takes 4-10 s a model and
#: sampling a power analysis's data set about 0.5 s, so repeated analyses of one design
#: (`hai analyze`'s tests, SBC's data sets, the power analysis's and the sweep's seeds) compile
#: each model once.
_COMPILED: OrderedDict[tuple[Any, ...], Any] = OrderedDict()
_COMPILED_KEPT = 8


def compiled_model(
    data: pd.DataFrame,
    conditions: Sequence[str],
    var_names: Sequence[str],
    covariates: Sequence[str] = (),
    participant_level: bool = False,
    spreads_by_condition: bool = False,
) -> Any:
    """nutpie's compiled model for ``data``: from this process's cache (with ``data``'s arrays)
    when a data set of the same design was compiled before, else compiled now."""
    import nutpie

    d = design(data, conditions, covariates, participant_level, spreads_by_condition)
    key = d.key(var_names)
    hit = _COMPILED.get(key)
    if hit is not None:
        _COMPILED.move_to_end(key)
        return hit.with_data(**d.arrays)
    compiled = nutpie.compile_pymc_model(_model(d), var_names=list(var_names))
    _COMPILED[key] = compiled
    while len(_COMPILED) > _COMPILED_KEPT:
        _COMPILED.popitem(last=False)
    return compiled


def fit(
    data: pd.DataFrame,
    conditions: Sequence[str],
    *,
    chains: int = 4,
    iterations: int = 10_000,
    warmup: int = 5_000,
    seed: int = 1,
    sampler: str = "nutpie",
    progress: bool = False,
    covariates: Sequence[str] = (),
    cores: int | None = None,
    participant_level: bool = False,
    spreads_by_condition: bool = False,
) -> BayesFit:
    """Sample the posterior and summarise it per condition (``cores``: default one per chain)."""
    check_mcmc_settings(chains, iterations, warmup)
    if sampler not in SAMPLERS:
        raise InputError(f"--sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
    conditions = [c for c in conditions if (data["condition"] == c).any()]
    if not conditions or data.empty:
        raise InputError("no pole tasks to fit the Bayesian model to")
    az, pm = _import_pymc()
    draws = iterations - warmup
    cores = cores or max(1, min(chains, os.cpu_count() or 1))
    t0 = time.perf_counter()
    kept = kept_variables(covariates, participant_level)
    accept = target_accept(participant_level)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if sampler == "nutpie":
            import nutpie

            compiled = compiled_model(data, conditions, kept, covariates, participant_level, spreads_by_condition)
            t1 = time.perf_counter()
            idata = nutpie.sample(
                compiled, draws=draws, tune=warmup, chains=chains, cores=cores, seed=seed,
                save_warmup=False, progress_bar=progress, target_accept=accept,
            )  # fmt: skip
        else:
            model = build_model(data, conditions, covariates, participant_level, spreads_by_condition)
            t1 = time.perf_counter()
            with model:
                idata = pm.sample(
                    draws=draws, tune=warmup, chains=chains, cores=cores, random_seed=seed,
                    progressbar=progress, compute_convergence_checks=False, var_names=kept,
                    target_accept=accept,
                )  # fmt: skip
        t2 = time.perf_counter()
        post = idata.posterior
        rhat = az.rhat(post[["mu0", "mu1"]])
        ess = az.ess(post[["mu0", "mu1"]], method="bulk")
    divergences = int(idata.sample_stats["diverging"].sum()) if "diverging" in idata.sample_stats else None

    rng = np.random.default_rng(seed)
    summary: dict[str, dict[str, float]] = {}
    curves: dict[str, dict[str, np.ndarray]] = {}
    draws_out: dict[str, dict[str, np.ndarray]] = {}

    def spread(name: str, cond: str) -> np.ndarray:
        s = post[name].sel(condition=cond) if spreads_by_condition else post[name]
        return s.to_numpy().ravel()

    for cond in conditions:
        s0, s1, s2 = spread("sigma0", cond), spread("sigma1", cond), spread("sigma2", cond)
        mu0 = post["mu0"].sel(condition=cond).to_numpy().ravel()
        mu1 = post["mu1"].sel(condition=cond).to_numpy().ravel()
        q0 = np.quantile(mu0, [0.025, 0.10, 0.90, 0.975])
        q1 = np.quantile(mu1, [0.025, 0.10, 0.90, 0.975])
        summary[cond] = {
            "p_mu1_positive": float(np.mean(mu1 > 0)),
            "mu1_mean": float(mu1.mean()),
            "mu1_q025": float(q1[0]), "mu1_q10": float(q1[1]), "mu1_q90": float(q1[2]), "mu1_q975": float(q1[3]),
            "mu0_mean": float(mu0.mean()),
            "mu0_q025": float(q0[0]), "mu0_q10": float(q0[1]), "mu0_q90": float(q0[2]), "mu0_q975": float(q0[3]),
            "rhat_max": float(max(rhat["mu0"].sel(condition=cond), rhat["mu1"].sel(condition=cond))),
            "ess_min": float(min(ess["mu0"].sel(condition=cond), ess["mu1"].sel(condition=cond))),
            "sigma1_mean": float(s1.mean()), "sigma2_mean": float(s2.mean()),
        }  # fmt: skip
        line = mu0[:, None] + mu1[:, None] * M_GRID[None, :]
        # A new trial's a_void at m: draw its beta0, beta1, then the observation noise.
        b0 = mu0 + s0 * rng.standard_normal(mu0.size)
        b1 = mu1 + s1 * rng.standard_normal(mu1.size)
        pred = b0[:, None] + b1[:, None] * M_GRID[None, :] + s2[:, None] * rng.standard_normal(line.shape)
        curves[cond] = {
            "m": M_GRID,
            "mean": line.mean(axis=0),
            "low": np.quantile(line, 0.025, axis=0),
            "high": np.quantile(line, 0.975, axis=0),
            "pred_low": np.quantile(pred, 0.025, axis=0),
            "pred_high": np.quantile(pred, 0.975, axis=0),
        }
        draws_out[cond] = {"mu0": mu0, "mu1": mu1}
    mcmc = {
        "chains": chains,
        "iter": iterations,
        "warmup": warmup,
        "draws": chains * draws,
        "sampler": sampler,
        "seed": seed,
        "divergences": divergences,
        "target_accept": accept,
        "rhat_max": float(max(float(rhat["mu0"].max()), float(rhat["mu1"].max()))),
        "ess_bulk_min": float(min(float(ess["mu0"].min()), float(ess["mu1"].min()))),
        "spreads_by_condition": spreads_by_condition,
        "sigma0_mean": float(post["sigma0"].mean()),
        "sigma1_mean": float(post["sigma1"].mean()),
        "sigma2_mean": float(post["sigma2"].mean()),
        "sigma_p_mean": float(post["sigma_p"].mean()) if participant_level else None,
        "gamma_mean": dict(zip(covariates, post["gamma"].mean(axis=(0, 1)).to_numpy().tolist())) if covariates else {},
        "n_obs": int(len(data)),
        "n_trials": int(data["trial_id"].nunique()),
        "compile_seconds": t1 - t0,
        "sample_seconds": t2 - t1,
        "priors": {k: list(v) for k, v in PRIORS.items()},
    }
    return BayesFit(conditions=list(conditions), summary=summary, mcmc=mcmc, curves=curves, draws=draws_out)
