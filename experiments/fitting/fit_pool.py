"""Fitting per participant: a participant's trials pooled into one posterior of (psi, c0) (docs/FIT.md).

A participant keeps their psi and c0 across trials (the simulation's participant does, and
the paper treats psi as the person's), so each trial's posterior is one more piece of
evidence about the same two numbers. Recovery statistics over simulated participants
carry intervals that respect the clustering of trials in participants.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from experiments.fitting.fit import FitSettings, TrialFit, clearance_prior, summarise

PARTICIPANT_COLUMNS = [
    "participant_id",
    "n_trials",
    "psi",
    "psi_lo90",
    "psi_hi90",
    "c0",
    "c0_lo90",
    "c0_hi90",
    "clearance",
    "n_ticks",
    "psi_at_edge",
    "c0_at_edge",
]


def pool_participants(fits: Mapping[tuple[str, int], TrialFit], settings: FitSettings = FitSettings()) -> dict[str, TrialFit]:
    """One posterior per participant from all their trials: the product of the trials' tempered likelihoods."""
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


def participant_table(fits: Mapping[tuple[str, int], TrialFit], settings: FitSettings = FitSettings()) -> pd.DataFrame:
    """One row per participant (fits_participants.csv): the pooled estimates and 90 % intervals."""
    n = pd.Series([pid for pid, _ in fits]).value_counts()
    rows = [{"participant_id": pid, "n_trials": int(n[pid]), "psi": f.psi, "psi_lo90": f.psi_lo, "psi_hi90": f.psi_hi, "c0": f.c0,
             "c0_lo90": f.c0_lo, "c0_hi90": f.c0_hi, "clearance": f.clearance, "n_ticks": f.n_ticks,
             "psi_at_edge": f.psi_at_edge, "c0_at_edge": f.c0_at_edge} for pid, f in pool_participants(fits, settings).items()]  # fmt: skip
    return pd.DataFrame(rows, columns=PARTICIPANT_COLUMNS)


def corr_interval(
    x: Sequence[float], y: Sequence[float], clusters: Sequence[str] | None = None, *, draws: int = 2000, seed: int = 1
) -> tuple[float, float, float]:
    """Pearson r with its 95 % interval: Fisher's z for independent units, else a bootstrap over clusters (percentile)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    r = float(np.corrcoef(x, y)[0, 1])
    if clusters is None:
        half = 1.959964 / math.sqrt(len(x) - 3)
        return r, math.tanh(math.atanh(r) - half), math.tanh(math.atanh(r) + half)
    labels, idx = np.unique(np.asarray(clusters, dtype=str), return_inverse=True)
    members = [np.flatnonzero(idx == i) for i in range(len(labels))]
    rng = np.random.default_rng(seed)
    rs = []
    for _ in range(draws):
        take = np.concatenate([members[i] for i in rng.integers(len(labels), size=len(labels))])
        rs.append(np.corrcoef(x[take], y[take])[0, 1])
    lo, hi = np.nanquantile(rs, [0.025, 0.975])
    return r, float(lo), float(hi)
