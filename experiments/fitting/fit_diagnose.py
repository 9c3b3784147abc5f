"""Where `hai fit` loses information (docs/FIT.md, "Where the information is lost"): the
recovery study's design on a tuning seed, simulated with or without the participant's
perception error, fitted with the clearance marginalised or known.

    nice -n 19 python -m experiments.fitting.fit_diagnose --seed 1001 [--no-perception] [--true-clearance]
        [--perception-draws N [--perception-average likelihood]] [--temperature T] [--clearance-step 0.05]
    nice -n 19 python -m experiments.fitting.fit_diagnose --seed 1001 --temperatures 0.05:0.5:0.01

Oracle runs only: a real log has the perception error in it and no true clearance. Use
the tuning seeds (1001-1002), never the measurement seeds (experiments/fitting/fit_recovery.py).

`--temperatures` is the rule that sets FitSettings.temperature (docs/FIT.md): the trials
are fitted once and re-tempered at each T (exact: a fit keeps its untempered
log-likelihood, and its AR(1) factor does not depend on T); the rule takes the T whose
90 % intervals cover c0 in the share of the trials nearest the nominal 90 % (ties: the
largest such T, the narrowest intervals).
"""

from __future__ import annotations

import argparse
import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from experiments.fitting.fit import FitSettings, TrialFit, clearance_prior, fit_trial, summarise
from experiments.fitting.fit_pool import pool_participants
from experiments.fitting.fit_recovery import MEASURE_SEEDS, RECOVERY_POPULATION
from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS
from experiments.simulation.simulate import drawn_participants, simulate_frames
from model.params import ParticipantConfig, Spread

#: The rule's target: the share of a tuning seed's trials whose 90 % interval covers c0.
NOMINAL = 0.90
RULE = f"the T whose coverage90_c0 is nearest {NOMINAL} (ties: the largest T)"


def retemper(fit: TrialFit, settings: FitSettings, temperature: float) -> TrialFit:
    """The fit `fit_trial` would give with `temperature` instead of `settings.temperature`
    (one perception draw or none: the likelihood average tempers inside the fit)."""
    if settings.perception_draws > 0 and settings.perception_average == "likelihood":
        raise ValueError("a likelihood-averaged fit cannot be re-tempered: fit it again at each temperature")
    with np.errstate(divide="ignore"):
        log_prior = np.log(clearance_prior(settings.clearance_prior))
    return summarise(fit.loglik, fit.temper * temperature / settings.temperature, fit.n_ticks, log_prior)


def _row(f: TrialFit, truth: ParticipantConfig) -> dict[str, Any]:
    return {"psi": f.psi, "psi_lo": f.psi_lo, "psi_hi": f.psi_hi, "c0": f.c0, "c0_lo": f.c0_lo, "c0_hi": f.c0_hi,
            "psi_true": truth.psi, "c0_true": truth.initial.c}  # fmt: skip


def _fit_kept(job: tuple[pd.DataFrame, ParticipantConfig, bool, FitSettings]) -> TrialFit:
    rows, truth, true_clearance, settings = job
    if true_clearance:
        settings = replace(settings, clearance_prior=Spread(mean=truth.behaviour.personal_distance, sd=0.0))
    return fit_trial(rows, settings)


def _stats(df: pd.DataFrame) -> dict[str, float]:
    cover = lambda n: float(((df[f"{n}_lo"] <= df[f"{n}_true"]) & (df[f"{n}_true"] <= df[f"{n}_hi"])).mean())  # noqa: E731
    return {
        "psi_corr": round(float(np.corrcoef(df.psi, df.psi_true)[0, 1]), 3),
        "c0_corr": round(float(np.corrcoef(df.c0, df.c0_true)[0, 1]), 3),
        "coverage90_psi": round(cover("psi"), 3),
        "coverage90_c0": round(cover("c0"), 3),
    }


def temperature_scan(
    fits: dict[tuple[str, int], TrialFit], truth: dict[str, ParticipantConfig], settings: FitSettings, temperatures: list[float]
) -> dict[str, Any]:
    """Per T: per-trial and pooled recovery of the fits re-tempered at T; `chosen`: the rule's T."""
    rows = []
    for t in temperatures:
        at = {k: retemper(f, settings, t) for k, f in fits.items()}
        trials = pd.DataFrame([_row(f, truth[pid]) for (pid, _), f in at.items()])
        pooled = pd.DataFrame([_row(f, truth[pid]) for pid, f in pool_participants(at, settings).items()])
        rows.append({"temperature": round(t, 6), **_stats(trials), **{f"pooled_{k}": v for k, v in _stats(pooled).items()}})
    return {"trials": len(fits), "rule": RULE, "chosen": choose(rows), "scan": rows}


def choose(scan: list[dict[str, Any]]) -> float:
    """The rule's T from a scan's rows (each with `temperature` and `coverage90_c0`)."""
    return float(max(scan, key=lambda r: (-round(abs(r["coverage90_c0"] - NOMINAL), 9), r["temperature"]))["temperature"])


def _temperatures(text: str) -> list[float]:
    """`0.05:0.5:0.01` (start:stop:step, inclusive) or `0.1,0.15,0.2`."""
    try:
        if ":" in text:
            lo, hi, step = (float(x) for x in text.split(":"))
            if step <= 0 or hi < lo:
                raise ValueError
            return [round(float(x), 6) for x in np.arange(lo, hi + step / 2, step)]
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"--temperatures: start:stop:step or comma-separated positive numbers, got {text!r}") from None


def _fit(job: tuple[pd.DataFrame, ParticipantConfig, bool, FitSettings]) -> dict[str, Any]:
    rows, truth, true_clearance, settings = job
    if true_clearance:  # all the prior's mass on the grid value nearest the truth
        settings = replace(settings, clearance_prior=Spread(mean=truth.behaviour.personal_distance, sd=0.0))
    f = fit_trial(rows, settings)
    return {"psi": f.psi, "psi_lo": f.psi_lo, "psi_hi": f.psi_hi, "c0": f.c0, "c0_lo": f.c0_lo, "c0_hi": f.c0_hi,
            "psi_true": truth.psi, "c0_true": truth.initial.c, "scored": f.n_ticks, "rows": len(rows)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1001)
    ap.add_argument("--no-perception", action="store_true", help="the simulated participant sees the robot exactly")
    ap.add_argument("--true-clearance", action="store_true", help="the fit is given each participant's clearance")
    ap.add_argument(
        "--perception-draws", type=int, default=FitSettings.perception_draws, help="average the state over N perception-error draws"
    )
    ap.add_argument("--perception-average", choices=["state", "likelihood"], default="state", help="what the draws average")
    ap.add_argument("--temperature", type=float, default=FitSettings.temperature)
    ap.add_argument("--clearance-step", type=float, default=0.1, help="m: the clearance grid's step over 0.7-1.5 m")
    ap.add_argument("--temperatures", help="the rule that sets T: start:stop:step or T1,T2,...; prints the scan as JSON")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    if 2000 <= a.seed < 3000 or a.seed in MEASURE_SEEDS:
        ap.error(f"{a.seed} is a measurement seed (2001-2005 and up): diagnose on the tuning seeds 1001-1002")
    temps = _temperatures(a.temperatures) if a.temperatures else None
    if temps is not None and (not temps or min(temps) <= 0):
        ap.error("--temperatures: positive numbers")
    if a.clearance_step != 0.1:  # before the pool forks, like --no-perception
        import experiments.fitting.fit as fit

        fit.CLEAR_GRID = np.round(np.arange(0.7, 1.5 + 1e-9, a.clearance_step), 6)
    if a.no_perception:  # before the pool forks: the workers inherit it
        import model.participant as mp

        mp.SimulatedParticipant.perceive = lambda self, robot: robot  # type: ignore[method-assign]
    kw = dict(trials_per_condition=PAPER_COUNTS, conditions=PAPER_CONDITIONS, seed=a.seed, population=RECOVERY_POPULATION)
    sim = simulate_frames(**kw, workers=a.workers, progress=False)
    truth = drawn_participants(**kw)
    rows = sim["samples"][sim["samples"]["phase"] == "trial"]
    settings = FitSettings(temperature=a.temperature, perception_draws=a.perception_draws, perception_average=a.perception_average)
    groups = [(k, g.sort_values("tick", kind="stable")) for k, g in rows.groupby(["participant_id", "trial"], sort=False)]
    jobs = [(g, truth[pid], a.true_clearance, settings) for (pid, _), g in groups]
    if temps is not None:
        with ProcessPoolExecutor(a.workers) as pool:
            kept = dict(zip([(str(pid), int(t)) for (pid, t), _ in groups], pool.map(_fit_kept, jobs)))
        scan = temperature_scan(kept, truth, settings, temps)
        print(json.dumps({"seed": a.seed, "temperature_fitted": settings.temperature, **scan, "loadavg": list(os.getloadavg())}))
        return
    with ProcessPoolExecutor(a.workers) as pool:
        df = pd.DataFrame(list(pool.map(_fit, jobs)))
    cover = lambda n: float(((df[f"{n}_lo"] <= df[f"{n}_true"]) & (df[f"{n}_true"] <= df[f"{n}_hi"])).mean())  # noqa: E731
    print({"trials": len(df), "psi_corr": round(float(np.corrcoef(df.psi, df.psi_true)[0, 1]), 3), "c0_corr": round(float(np.corrcoef(df.c0, df.c0_true)[0, 1]), 3),
           "coverage90_psi": round(cover("psi"), 3), "coverage90_c0": round(cover("c0"), 3),
           "scored_share": round(float(df.scored.sum() / df.rows.sum()), 3)})  # fmt: skip


if __name__ == "__main__":
    main()
