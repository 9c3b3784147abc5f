"""Recovery of (psi, c0) by experiments/fit.py on simulated experiments with known truth.

The paper's design (54 trials, 23 participants) simulated with `RECOVERY_POPULATION`,
each trial fitted, and the fits compared with each participant's drawn parameters:
correlations and the share of 90 % intervals that cover the truth (docs/FIT.md).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pandas as pd

from experiments.design import PAPER_CONDITIONS, PAPER_COUNTS
from experiments.fit import FitSettings, TrialFit, clearance_prior, fit_export, summarise
from experiments.simulate import drawn_participants, simulate_frames
from model.params import PopulationConfig, Spread

#: Participants whose psi and c0 differ enough to be told apart (the default population's
#: SDs are 0.003 and 0.15); the social gain K at its centre, the value the fit assumes
#: (K and c0 enter the heading only as their product: docs/FIT.md). Other spreads default.
RECOVERY_POPULATION = PopulationConfig(
    psi=Spread(mean=-0.02, sd=0.015, low=-0.05, high=0.0),
    c0=Spread(mean=0.0, sd=0.45, low=-0.9, high=0.9),
    social_gain=Spread(mean=1.25, sd=0.0, low=0.3, high=3.0),
)
#: Seeds of the measurement; the method's constants were set on seeds 1001-1002 (docs/FIT.md).
MEASURE_SEEDS = (2001,)


def recovery(seeds: tuple[int, ...] = MEASURE_SEEDS, population: PopulationConfig = RECOVERY_POPULATION, workers: int = 2, progress: bool = False) -> tuple[dict[str, Any], pd.DataFrame]:
    t0 = time.perf_counter()
    tables, pooled, all_fits = [], [], {}
    for seed in seeds:
        sim = simulate_frames(trials_per_condition=PAPER_COUNTS, conditions=PAPER_CONDITIONS, seed=seed, population=population, workers=workers, progress=progress)
        truth = drawn_participants(trials_per_condition=PAPER_COUNTS, conditions=PAPER_CONDITIONS, seed=seed, population=population)
        fits, by_trial = fit_export(sim["samples"], sim["trials"], FitSettings(), progress=progress, workers=workers)
        all_fits.update(by_trial if len(seeds) == 1 else {})
        for pid, f in pool_participants(by_trial).items():
            pooled.append((f.psi, f.psi_lo, f.psi_hi, truth[pid].psi, f.c0, f.c0_lo, f.c0_hi, truth[pid].initial.c))
        fits["seed"] = seed
        fits["psi_true"] = [truth[p].psi for p in fits["participant_id"]]
        fits["c0_true"] = [truth[p].initial.c for p in fits["participant_id"]]
        tables.append(fits)
    df = pd.concat(tables, ignore_index=True).dropna(subset=["psi"])

    def cover(name: str) -> float:
        return float(((df[f"{name}_lo90"] <= df[f"{name}_true"]) & (df[f"{name}_true"] <= df[f"{name}_hi90"])).mean())

    result = {
        "trials": int(len(df)),
        "psi_corr": round(float(np.corrcoef(df["psi"], df["psi_true"])[0, 1]), 3),
        "c0_corr": round(float(np.corrcoef(df["c0"], df["c0_true"])[0, 1]), 3),
        "coverage90_psi": round(cover("psi"), 3),
        "coverage90_c0": round(cover("c0"), 3),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    df.attrs["fits"] = all_fits  # the per-trial posteriors, for a figure (one seed only)
    p = np.array(pooled)
    df.attrs["pooled"] = {
        "participants": int(len(p)),
        "psi_corr": round(float(np.corrcoef(p[:, 0], p[:, 3])[0, 1]), 3),
        "c0_corr": round(float(np.corrcoef(p[:, 4], p[:, 7])[0, 1]), 3),
        "coverage90_psi": round(float(np.mean((p[:, 1] <= p[:, 3]) & (p[:, 3] <= p[:, 2]))), 3),
        "coverage90_c0": round(float(np.mean((p[:, 5] <= p[:, 7]) & (p[:, 7] <= p[:, 6]))), 3),
    }
    return result, df


def pool_participants(fits: dict[tuple[str, int], TrialFit], settings: FitSettings = FitSettings()) -> dict[str, TrialFit]:
    """One posterior per participant from all their trials (they keep psi and c0 across
    trials in the simulation): the product of the trials' tempered likelihoods."""
    by: dict[str, list[TrialFit]] = {}
    for (pid, _), f in sorted(fits.items()):
        by.setdefault(pid, []).append(f)
    out = {}
    for pid, fs in by.items():
        # Each trial's kappa is its own: marginalise it per trial, then multiply; the
        # clearance is the participant's, so the joints multiply, with its prior once.
        logs = [np.log(np.maximum(f.joint, 1e-300)) for f in fs if f.joint is not None]
        with np.errstate(divide="ignore"):
            log_prior = np.log(clearance_prior(settings.clearance_prior))
        total = np.sum(logs, axis=0) - (len(logs) - 1) * np.where(np.isfinite(log_prior), log_prior, 0.0)[:, None, None]
        out[pid] = summarise(total[None], 1.0, sum(f.n_ticks for f in fs))
    return out
