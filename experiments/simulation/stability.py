"""How steady the robot's estimate of a keyboard participant is (docs/MODEL.md, "Estimation h").

A robot whose estimate of a person sits at +-1 or swings from strongly negative to strongly
positive is reacting to the input device, not to the person; its behaviour (the
experimental manipulation) follows the swings. Two measures per trial, from the samples'
`est_c` / `est_a` columns (model-robot trials only):

* saturated: the share of ticks with |estimate| >= 0.99;
* strong flips per minute: changes from <= -0.5 to >= +0.5 or back (a run between the
  two counts once, however long it stays in between).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from model.params import DT

SATURATED = 0.99
STRONG = 0.5
TICK_S = DT  # the model's tick: one logged row


def strong_flips(values: np.ndarray, strong: float = STRONG) -> int:
    """How often the series goes from <= -strong to >= +strong or back."""
    side = np.where(values >= strong, 1, np.where(values <= -strong, -1, 0))
    side = side[side != 0]
    return int(np.count_nonzero(side[1:] != side[:-1])) if side.size else 0


def trial_stability(est: np.ndarray, tick_s: float = TICK_S) -> dict[str, float]:
    """Saturated share and strong flips per minute of one trial's estimates (NaN rows dropped)."""
    est = est[np.isfinite(est)]
    minutes = est.size * tick_s / 60.0
    if est.size == 0:
        return {"saturated": math.nan, "flips_per_min": math.nan, "minutes": 0.0}
    return {
        "saturated": float(np.mean(np.abs(est) >= SATURATED)),
        "flips_per_min": strong_flips(est) / minutes,
        "minutes": minutes,
    }


def stability(samples: pd.DataFrame, columns: Sequence[str] = ("est_a", "est_c")) -> dict[str, Any]:
    """Per column: the saturated share and flips per minute over all model-robot trial ticks,
    and their spread over trials (median, min, max)."""
    rows = samples[(samples["phase"] == "trial") & samples["est_a"].notna()] if "phase" in samples else samples
    out: dict[str, Any] = {}
    for col in columns:
        per = [trial_stability(g[col].to_numpy(float)) for _, g in rows.groupby(["participant_id", "trial"], sort=False)]
        per = [p for p in per if p["minutes"] > 0]
        if not per:
            out[col] = {"trials": 0}
            continue
        minutes = sum(p["minutes"] for p in per)
        sat = sum(p["saturated"] * p["minutes"] for p in per) / minutes
        flips = sum(p["flips_per_min"] * p["minutes"] for p in per) / minutes
        out[col] = {
            "trials": len(per),
            "minutes": round(minutes, 2),
            "saturated": round(sat, 4),
            "flips_per_min": round(flips, 3),
            "saturated_trials": _spread([p["saturated"] for p in per]),
            "flips_per_min_trials": _spread([p["flips_per_min"] for p in per]),
        }
    return out


def _spread(v: list[float]) -> dict[str, float]:
    a = np.asarray(v, float)
    return {"median": round(float(np.median(a)), 4), "min": round(float(a.min()), 4), "max": round(float(a.max()), 4)}


def simulated_stability(
    seeds: Sequence[int], methods: Sequence[str] = ("window", "held"), locomotion: str = "keyboard", trials: int = 3
) -> dict[str, Any]:
    """Simulated keyboard trials under each of h's variants: the same participants and seeds,
    `trials` trials per model-robot condition per seed; per method the pooled measures and
    the per-seed values."""
    from experiments.simulation.simulate import estimator_options, simulate_frames

    conditions = ("psi=0.001", "psi=0.005", "psi=0.01")
    out: dict[str, Any] = {}
    for method in methods:
        per_seed = []
        frames = []
        for seed in seeds:
            sim = simulate_frames(trials_per_condition=[trials] * len(conditions), conditions=conditions, seed=seed,
                                  robot=estimator_options(method), workers=1, locomotion=locomotion)  # type: ignore[arg-type]  # fmt: skip
            s = sim["samples"]
            frames.append(s)
            per_seed.append({"seed": seed, **{k: {m: v[m] for m in ("saturated", "flips_per_min")} for k, v in stability(s).items()}})
        out[method] = {"pooled": stability(pd.concat(frames, ignore_index=True)), "per_seed": per_seed}
    return out
