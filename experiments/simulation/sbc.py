"""Simulation-based calibration of the Bayesian model (`hai simulate sbc`, docs/reproduction/SBC.md).

Talts et al. (2018), "Validating Bayesian inference algorithms with simulation-based
calibration" (arXiv:1804.06788): draw the parameters from the prior, simulate a data set
from the model, fit it, and count how many of L (roughly independent, thinned) posterior
draws fall below the drawn value. If the sampler and the model's code are right, that
rank is uniform on 0..L for every parameter; a chi-square test over B bins checks it.

The data sets keep the paper's design (54 trials, 11 / 16 / 14 / 13 per condition, the
pole tasks at m = 1..10 less two object tasks), so the model is compiled once per worker
and refitted to each new outcome (``y_obs`` is shared data in experiments/analysis/bayes.py).
Data sets run on Dask as the sweep does; each is seeded by its index.

``repeated`` checks the model `hai analyze` reports beside the paper's (results.json
``repeated.bayes``): each condition's own spreads, a participant level and the trial order,
on the same design shared by 23 participants as `hai simulate experiment` shares it.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import scipy.stats

from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS, assign

#: The paper's protocol has two object tasks among ten; their places here are fixed.
OBJECT_TASKS = (4, 8)


@dataclass(frozen=True)
class SBCConfig:
    datasets: int = 200
    draws: int = 99  # kept after thinning: ranks take L + 1 = 100 values, 10 per bin
    thin: int = 4
    warmup: int = 400
    bins: int = 10
    seed: int = 1
    conditions: tuple[str, ...] = PAPER_CONDITIONS
    counts: tuple[int, ...] = PAPER_COUNTS
    repeated: bool = False


def design(cfg: SBCConfig) -> pd.DataFrame:
    """trial_id, condition, m of every pole task of the design; with ``repeated`` also
    participant_id and order (0 for a participant's first trial)."""
    if cfg.repeated:
        trials = [(f"p{a.index:02d}", k, c) for a in assign(cfg.counts, cfg.conditions, seed=cfg.seed) for k, c in enumerate(a.conditions)]
    else:
        trials = [(None, 0, c) for c, n in zip(cfg.conditions, cfg.counts) for _ in range(n)]
    rows = []
    for i, (person, order, cond) in enumerate(trials, start=1):
        extra = {"participant_id": person, "order": float(order)} if cfg.repeated else {}
        rows += [{"trial_id": f"t{i:03d}", "condition": cond, "m": float(m), **extra} for m in range(1, 11) if m not in OBJECT_TASKS]
    return pd.DataFrame(rows)


def prior_draw(rng: np.random.Generator, conditions: Sequence[str], repeated: bool = False) -> dict[str, float]:
    """One draw of every scalar parameter from experiments/analysis/bayes.py's priors, named as
    reported (mu0[psi=0.001], ...); with ``repeated`` the spreads per condition (sigma0[RW], ...),
    sigma_p and the order's slope gamma."""
    from experiments.analysis.bayes import PRIORS

    k = len(conditions)
    mu0 = rng.normal(PRIORS["mu0"][1], PRIORS["mu0"][2], k)
    mu1 = rng.normal(PRIORS["mu1"][1], PRIORS["mu1"][2], k)
    out = {f"mu0[{c}]": float(v) for c, v in zip(conditions, mu0)} | {f"mu1[{c}]": float(v) for c, v in zip(conditions, mu1)}
    for s in ("sigma0", "sigma1", "sigma2"):
        if repeated:
            out |= {f"{s}[{c}]": float(v) for c, v in zip(conditions, np.abs(rng.normal(0.0, PRIORS[s][1], k)))}
        else:
            out[s] = float(abs(rng.normal(0.0, PRIORS[s][1])))
    if repeated:
        out["sigma_p"] = float(abs(rng.normal(0.0, PRIORS["sigma_p"][1])))
        out["gamma"] = float(rng.normal(PRIORS["gamma"][1], PRIORS["gamma"][2]))
    return out


def simulate(d: pd.DataFrame, theta: Mapping[str, float], rng: np.random.Generator) -> np.ndarray:
    """a_void of every row of the design under the model (paper Eq. 8-10) with parameters
    ``theta``; with sigma_p in it, each participant's intercept drawn N(0, sigma_p) (the
    model's population, which bayes.py samples in other coordinates) and gamma per trial of order."""
    trials, idx = np.unique(d["trial_id"].to_numpy(str), return_inverse=True)
    cond = d.groupby("trial_id", sort=True)["condition"].first().reindex(trials).to_numpy(str)

    def spread(name: str) -> np.ndarray:  # per trial: the condition's own, else the shared one
        return np.array([theta[f"{name}[{c}]"] if f"{name}[{c}]" in theta else theta[name] for c in cond])

    b0 = np.array([theta[f"mu0[{c}]"] for c in cond]) + spread("sigma0") * rng.standard_normal(len(trials))
    b1 = np.array([theta[f"mu1[{c}]"] for c in cond]) + spread("sigma1") * rng.standard_normal(len(trials))
    mean = b1[idx] * d["m"].to_numpy(float) + b0[idx]
    if "sigma_p" in theta:
        people, p_idx = np.unique(d["participant_id"].to_numpy(str), return_inverse=True)
        mean = mean + theta["sigma_p"] * rng.standard_normal(len(people))[p_idx] + theta["gamma"] * d["order"].to_numpy(float)
    return mean + spread("sigma2")[idx] * rng.standard_normal(len(d))


def ranks(truth: float, draws: np.ndarray) -> int:
    """How many posterior draws lie below the true value (0..len(draws))."""
    return int(np.sum(np.asarray(draws) < truth))


def uniformity(r: np.ndarray, n_draws: int, bins: int) -> dict[str, Any]:
    """Histogram of ranks 0..n_draws in ``bins`` equal bins and the chi-square test of uniformity."""
    if (n_draws + 1) % bins:
        raise ValueError(f"draws + 1 ({n_draws + 1}) must be a multiple of bins ({bins}) for equal bins")
    counts = np.bincount(np.asarray(r, dtype=int) * bins // (n_draws + 1), minlength=bins)
    chi2, p = scipy.stats.chisquare(counts)
    return {"counts": counts.tolist(), "chi2": float(chi2), "chi2_p": float(p)}


def _fit_options(cfg: SBCConfig) -> dict[str, Any]:
    """`bayes.fit`'s options for the model calibrated: the repeated-measures one's or none."""
    from experiments.analysis.bayes import REPEATED

    return REPEATED if cfg.repeated else {}


def _target_accept(cfg: SBCConfig) -> float:
    from experiments.analysis.bayes import target_accept

    return target_accept(bool(_fit_options(cfg).get("participant_level", False)))


def _compiled(cfg: SBCConfig, d: pd.DataFrame, y: np.ndarray) -> Any:
    """The model for this design with outcomes ``y``: compiled once per worker process
    (experiments/analysis/bayes.py keeps it; numba's compilation dominates a small fit)."""
    from experiments.analysis.bayes import compiled_model, kept_variables

    options = _fit_options(cfg)
    kept = kept_variables(options.get("covariates", ()), options.get("participant_level", False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return compiled_model(d.assign(a_void=y), list(cfg.conditions), kept, **options)


def run_dataset(index: int, cfg: SBCConfig) -> dict[str, Any]:
    """Draw, simulate and fit data set ``index``; its ranks per parameter and the sampler's diagnostics."""
    import nutpie

    t0 = time.perf_counter()
    rng = np.random.default_rng([cfg.seed, index])
    d = design(cfg)
    theta = prior_draw(rng, cfg.conditions, cfg.repeated)
    y = simulate(d, theta, rng)
    compiled = _compiled(cfg, d, y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        idata = nutpie.sample(compiled, draws=cfg.draws * cfg.thin, tune=cfg.warmup, chains=1, cores=1,
                              seed=int(rng.integers(2**31)), save_warmup=False, progress_bar=False,
                              target_accept=_target_accept(cfg))  # fmt: skip
    post = idata.posterior.isel(draw=slice(cfg.thin - 1, None, cfg.thin))
    out: dict[str, int] = {}
    for name, true in theta.items():
        var, _, cond = name.partition("[")
        x = post[var].sel(condition=cond.rstrip("]")) if cond else post[var]
        out[name] = ranks(true, x.to_numpy().ravel())
    div = int(idata.sample_stats["diverging"].sum())
    return {"index": index, "ranks": out, "theta": theta, "divergences": div, "seconds": time.perf_counter() - t0}


def summarise(results: Sequence[Mapping[str, Any]], cfg: SBCConfig) -> dict[str, Any]:
    names = list(results[0]["ranks"])
    params = {n: uniformity(np.array([r["ranks"][n] for r in results]), cfg.draws, cfg.bins) for n in names}
    return {
        "parameters": params,
        "datasets": len(results),
        "draws": cfg.draws,
        "thin": cfg.thin,
        "warmup": cfg.warmup,
        "bins": cfg.bins,
        "repeated": cfg.repeated,
        "target_accept": _target_accept(cfg),
        "divergent_datasets": int(sum(r["divergences"] > 0 for r in results)),
        "seconds_per_dataset_median": float(np.median([r["seconds"] for r in results])),
    }


def run_sbc(
    cfg: SBCConfig, *, workers: int = 1, scheduler: str | None = None, progress: bool = False, log: Callable[[str], None] | None = None
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Every data set on Dask (``workers`` local single-threaded processes, or ``scheduler``); the summary and each data set's ranks."""
    if cfg.datasets < 1:
        raise ValueError("--datasets must be at least 1")
    if cfg.draws < 1 or cfg.thin < 1 or cfg.warmup < 1:
        raise ValueError("--draws, --thin and --warmup must be at least 1")
    if (cfg.draws + 1) % cfg.bins:
        raise ValueError(f"--draws + 1 ({cfg.draws + 1}) must be a multiple of --bins ({cfg.bins})")
    from experiments.simulation.cluster import run_all

    say = log or (lambda _m: None)
    t0 = time.perf_counter()
    results = list(run_all(run_dataset, [(i, cfg) for i in range(cfg.datasets)], workers=workers, scheduler=scheduler,
                           progress=progress, desc="SBC data sets"))  # fmt: skip
    results.sort(key=lambda r: r["index"])
    summary = summarise(results, cfg) | {"wall_seconds": time.perf_counter() - t0, "loadavg_after": list(os.getloadavg())}
    say(f"{cfg.datasets} data sets in {summary['wall_seconds']:.0f} s")
    return summary, results


def rank_figure(summary: Mapping[str, Any]) -> bytes:
    """One rank histogram per parameter with the 99 % band of a uniform bin count (binomial), as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.analysis.figures import to_png

    params = summary["parameters"]
    n, bins = summary["datasets"], summary["bins"]
    lo, hi = scipy.stats.binom.ppf([0.005, 0.995], n, 1 / bins)
    cols = 4
    rows = -(-len(params) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.3 * rows), squeeze=False)
    for ax, (name, p) in zip(axes.ravel(), params.items()):
        ax.axhspan(lo, hi, color="0.85", zorder=0)
        ax.bar(np.arange(bins), p["counts"], width=0.9, color="#3a6ea5")
        ax.set_title(f"{name}\nχ² p = {p['chi2_p']:.3f}", fontsize=8)
        ax.set_xticks([])
    for ax in axes.ravel()[len(params) :]:
        ax.axis("off")
    fig.suptitle(
        f"SBC rank histograms, {n} data sets, {summary['draws']} thinned draws each (grey: 99 % band of a uniform bin)", fontsize=9
    )
    fig.tight_layout()
    return to_png(fig)
