"""Recovery of (psi, c0) by experiments/fitting/fit.py on simulated experiments with known truth.

The paper's design (54 trials, 23 participants) simulated with `RECOVERY_POPULATION`,
each trial fitted, and the fits compared with each participant's drawn parameters:
correlations with 95 % intervals and the share of 90 % intervals that cover the truth,
per trial and pooled over each participant's trials (docs/FIT.md).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.fitting.fit import FitSettings, fit_export
from experiments.fitting.fit_pool import corr_interval, pool_participants
from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS
from experiments.simulation.simulate import drawn_participants, simulate_frames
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


POOLED_COLUMNS = ["psi", "psi_lo", "psi_hi", "psi_true", "c0", "c0_lo", "c0_hi", "c0_true"]


def _one_seed(
    seed: int, population: PopulationConfig, workers: int, progress: bool
) -> tuple[pd.DataFrame, pd.DataFrame, dict[Any, Any], float]:
    """One seed's per-trial fits with the truth, the pooled fit per participant, the trials' posteriors, and its seconds."""
    t0 = time.perf_counter()
    sim = simulate_frames(
        trials_per_condition=PAPER_COUNTS, conditions=PAPER_CONDITIONS, seed=seed, population=population, workers=workers, progress=progress
    )
    truth = drawn_participants(trials_per_condition=PAPER_COUNTS, conditions=PAPER_CONDITIONS, seed=seed, population=population)
    fits, by_trial = fit_export(sim["samples"], sim["trials"], FitSettings(), progress=progress, workers=workers)
    pooled = [
        (f.psi, f.psi_lo, f.psi_hi, truth[pid].psi, f.c0, f.c0_lo, f.c0_hi, truth[pid].initial.c)
        for pid, f in pool_participants(by_trial).items()
    ]
    fits["seed"] = seed
    fits["psi_true"] = [truth[p].psi for p in fits["participant_id"]]
    fits["c0_true"] = [truth[p].initial.c for p in fits["participant_id"]]
    return fits, pd.DataFrame(pooled, columns=POOLED_COLUMNS).assign(seed=seed), by_trial, time.perf_counter() - t0


def recovery(
    seeds: tuple[int, ...] = MEASURE_SEEDS,
    population: PopulationConfig = RECOVERY_POPULATION,
    workers: int = 2,
    progress: bool = False,
    cache: str | Path | None = None,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """`cache`: a folder keeping each seed's fits as it finishes (CACHE/seed-NNNN.json), so an
    interrupted run over many seeds resumes; a seed there is read, not fitted again."""
    t0 = time.perf_counter()
    tables, pooled, all_fits, seconds = [], [], {}, {}
    key = population.model_dump(mode="json")
    temperature = FitSettings().temperature
    for seed in seeds:
        path = Path(cache) / f"seed-{seed:04d}.json" if cache is not None else None
        if path is not None and path.exists():
            kept = json.loads(path.read_text(encoding="utf-8"))
            if kept["population"] != key:
                raise ValueError(f"{path} was fitted with another population; use another cache folder")
            if kept.get("temperature") != temperature:  # a fit with another T is another fit: its intervals differ
                raise ValueError(
                    f"{path} was fitted with temperature {kept.get('temperature')}, not this fit's {temperature}; "
                    "remove it or use another cache folder"
                )
            fits, pool, secs = pd.DataFrame(kept["trials"]), pd.DataFrame(kept["pooled"]), kept["seconds"]
        else:
            fits, pool, by_trial, secs = _one_seed(seed, population, workers, progress)
            all_fits.update(by_trial if len(seeds) == 1 else {})
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".tmp")
                tmp.write_text(json.dumps({"seed": seed, "population": key, "temperature": temperature, "seconds": round(secs, 1), "loadavg": list(os.getloadavg()),
                                           "trials": json.loads(fits.to_json(orient="records")), "pooled": json.loads(pool.to_json(orient="records"))}) + "\n", encoding="utf-8")  # fmt: skip
                os.replace(tmp, path)
        tables.append(fits)
        pooled.append(pool)
        seconds[seed] = round(secs, 1)
    df = pd.concat(tables, ignore_index=True).dropna(subset=["psi"])
    pooled_df = pd.concat(pooled, ignore_index=True)
    # Trials of one participant are not independent: the per-trial r's interval resamples participants.
    cluster = (df["seed"].astype(str) + "/" + df["participant_id"].astype(str)).to_numpy()
    r_psi, r_c0 = corr_interval(df["psi"], df["psi_true"], cluster), corr_interval(df["c0"], df["c0_true"], cluster)
    p_psi, p_c0 = corr_interval(pooled_df["psi"], pooled_df["psi_true"]), corr_interval(pooled_df["c0"], pooled_df["c0_true"])

    def share(lo: pd.Series, x: pd.Series, hi: pd.Series) -> float:
        return round(float(((lo <= x) & (x <= hi)).mean()), 3)

    result = {
        "seeds": list(seeds),
        "trials": int(len(df)),
        "psi_corr": round(r_psi[0], 3), "psi_corr_low": round(r_psi[1], 3), "psi_corr_high": round(r_psi[2], 3),
        "c0_corr": round(r_c0[0], 3), "c0_corr_low": round(r_c0[1], 3), "c0_corr_high": round(r_c0[2], 3),
        "coverage90_psi": share(df["psi_lo90"], df["psi_true"], df["psi_hi90"]),
        "coverage90_c0": share(df["c0_lo90"], df["c0_true"], df["c0_hi90"]),
        "participants": int(len(pooled_df)),
        "pooled_psi_corr": round(p_psi[0], 3), "pooled_psi_corr_low": round(p_psi[1], 3), "pooled_psi_corr_high": round(p_psi[2], 3),
        "pooled_c0_corr": round(p_c0[0], 3), "pooled_c0_corr_low": round(p_c0[1], 3), "pooled_c0_corr_high": round(p_c0[2], 3),
        "pooled_coverage90_psi": share(pooled_df["psi_lo"], pooled_df["psi_true"], pooled_df["psi_hi"]),
        "pooled_coverage90_c0": share(pooled_df["c0_lo"], pooled_df["c0_true"], pooled_df["c0_hi"]),
        "pooled_per_seed": {int(sd): {"psi_corr": round(_r(g["psi"], g["psi_true"]), 3), "c0_corr": round(_r(g["c0"], g["c0_true"]), 3),
                                      "coverage90_psi": share(g["psi_lo"], g["psi_true"], g["psi_hi"]),
                                      "coverage90_c0": share(g["c0_lo"], g["c0_true"], g["c0_hi"])} for sd, g in pooled_df.groupby("seed")},
        "seconds_per_seed": seconds,
        "seconds": round(time.perf_counter() - t0, 1),
    }  # fmt: skip
    df.attrs["fits"] = all_fits  # the per-trial posteriors, for a figure (one seed only)
    return result, df


def _r(x: pd.Series, y: pd.Series) -> float:
    return float(np.corrcoef(x, y)[0, 1]) if len(x) > 2 else float("nan")
