"""The population's spread, set against the paper's RW condition only (docs/MODEL.md).

The centres of the participant's constants come from the literature or are judgment
calls; how much participants differ is not in the literature. We scale the SDs of the
clearance, the social gain and the heading deadband by one factor and pick the factor
whose simulated RW trials (13 per seed, the paper's count) come closest to the paper's RW
per-trial SDs: a_void 0.08 and movement 12.24 m. The psi conditions are never run here.
A factor scales today's `PopulationConfig` (whose SDs are the calibrated ones, factor 3 of
the first run), so 1.0 is the population as it is:

    .venv/bin/python -m experiments.simulation.calibrate      # one line per factor
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from model.params import PopulationConfig

PAPER_RW_SD = {"a_void": 0.08, "movement": 12.24}
SPREAD_FIELDS = ("clearance", "social_gain", "deadband_deg")


def scaled(pop: PopulationConfig, factor: float) -> PopulationConfig:
    return pop.model_copy(update={f: getattr(pop, f).model_copy(update={"sd": getattr(pop, f).sd * factor}) for f in SPREAD_FIELDS})


def rw_spread(pop: PopulationConfig, seeds: Sequence[int], n_trials: int = 13) -> dict[str, float]:
    """Mean over seeds of the per-trial SD of a_void and movement in an RW-only experiment."""
    from experiments.data.measures import per_trial
    from experiments.data.tasks import build_tasks
    from experiments.simulation.simulate import simulate_frames

    sd_a, sd_m, mean_a, mean_m = [], [], [], []
    for s in seeds:
        sim = simulate_frames(trials_per_condition=[n_trials], conditions=["RW"], seed=s, population=pop)
        t = per_trial(build_tasks(sim["samples"]))
        sd_a.append(t["a_void"].std())
        sd_m.append(t["movement"].std())
        mean_a.append(t["a_void"].mean())
        mean_m.append(t["movement"].mean())
    return {
        "a_void_sd": float(np.mean(sd_a)),
        "movement_sd": float(np.mean(sd_m)),
        "a_void_mean": float(np.mean(mean_a)),
        "movement_mean": float(np.mean(mean_m)),
    }


def calibrate(factors: Sequence[float] = (0.5, 1.0, 2.0, 3.0), seeds: Sequence[int] = (101, 102, 103)) -> list[dict[str, float]]:
    """One row per factor with the RW spreads and the relative squared miss of both SDs."""
    rows = []
    for f in factors:
        r = rw_spread(scaled(PopulationConfig(), f), seeds)
        miss = ((r["a_void_sd"] - PAPER_RW_SD["a_void"]) / PAPER_RW_SD["a_void"]) ** 2 + (
            (r["movement_sd"] - PAPER_RW_SD["movement"]) / PAPER_RW_SD["movement"]
        ) ** 2
        rows.append({"factor": f, **r, "miss": miss})
    return rows


if __name__ == "__main__":
    for row in calibrate():
        print("  ".join(f"{k} {v:.4g}" for k, v in row.items()))
