"""The primary outcomes (docs/DATA.md, Statistics), computed here for `hai analyze`, the sweep
and the power analysis alike: the tasks that count, a_void and movement per trial with their
ANOVA and Tukey HSD, and the paper's Bayesian model of a_void on the movement index.

A simulated seed is analysed as an export is, so that a sweep's or a power run's numbers are
the ones `hai analyze` would print for the same data.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pandas as pd

from experiments.analysis import bayes, stats
from experiments.data.measures import per_trial
from experiments.data.schema import InputError, is_pole_target, sort_conditions


@dataclass(frozen=True)
class Primary:
    tasks: pd.DataFrame  # the analysed tasks (`select_tasks`)
    inclusion: dict[str, Any]  # the counts the report shows
    trials: pd.DataFrame  # per-trial means of the analysed tasks
    order: list[str]  # the conditions present, in the report's order
    avoid: dict[str, Any]  # `stats.compare` of the per-trial a_void
    movement: dict[str, Any]
    pole: pd.DataFrame  # the pole tasks with an a_void, with `m` (movement index) and `trial_id`


def select_tasks(trials: pd.DataFrame, tasks: pd.DataFrame, *, exclude_interrupted: bool) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Tasks that enter the statistics, and the counts the report always shows.

    Kept: phase ``trial``, trials with status ``done`` in ``trials`` (trials.csv), tasks
    reached (not skipped), and, with ``exclude_interrupted``, tasks without a pause.
    """
    t = tasks[tasks["phase"] == "trial"]
    key = ["participant_id", "trial"]
    done = trials.loc[trials["status"] == "done", key]
    n_in_export = int(t[key].drop_duplicates().shape[0])
    t = t.merge(done, on=key, how="inner")
    reached = t["reached"] == 1
    kept = t[reached]
    interrupted = kept["interrupted"] == 1
    pole = kept["target"].map(is_pole_target).astype(bool)
    counts = {
        "n_trials_in_export": n_in_export,
        "n_trials_analysed": int(t[key].drop_duplicates().shape[0]),
        "n_trials_not_done": n_in_export - int(t[key].drop_duplicates().shape[0]),
        "n_tasks_not_reached": int((~reached).sum()),
        "n_tasks_interrupted": int(interrupted.sum()),
        "n_pole_interrupted": int((interrupted & pole).sum()),
        "n_object_interrupted": int((interrupted & ~pole).sum()),
        "exclude_interrupted": bool(exclude_interrupted),
    }
    if exclude_interrupted:
        kept = kept[~interrupted]
    if kept.empty:
        raise InputError("no tasks left to analyse (no completed trial has a reached task)")
    pole = kept["target"].map(is_pole_target).astype(bool)
    counts["n_pole_tasks"] = int((pole & kept["a_void"].notna()).sum())
    counts["n_object_tasks"] = int((~pole).sum())
    return kept.reset_index(drop=True), counts


def primary(trials: pd.DataFrame, tasks: pd.DataFrame, *, exclude_interrupted: bool = False) -> Primary:
    """The frequentist primary outcomes of ``tasks`` (tasks.csv's rows, as `build_tasks` makes
    them) of the trials in ``trials`` (trials.csv's rows); InputError if nothing is left."""
    kept, inclusion = select_tasks(trials, tasks, exclude_interrupted=exclude_interrupted)
    means = per_trial(kept)
    order = sort_conditions(means["condition"])
    avoid = stats.compare(means["a_void"], means["condition"], order)
    movement = stats.compare(means["movement"], means["condition"], order)
    pole = kept[kept["target"].map(is_pole_target).astype(bool) & kept["a_void"].notna()].copy()
    if pole.empty:
        raise InputError("no pole task with a defined a_void is left to analyse")
    pole["m"] = pole["task"].astype(int)
    pole["trial_id"] = pole["participant_id"].astype(str) + "/" + pole["trial"].astype(str)
    return Primary(kept, inclusion, means, order, avoid, movement, pole)


def paper_fit(
    p: Primary,
    *,
    chains: int,
    iterations: int,
    warmup: int,
    seed: int,
    sampler: str = "nutpie",
    progress: bool = False,
    cores: int | None = None,
    spreads_by_condition: bool = False,
) -> bayes.BayesFit:
    """The paper's hierarchical model (Eq. 8-10) of the pole tasks' a_void on the movement index
    (``spreads_by_condition``: each condition with its own sigmas, experiments/analysis/bayes.py)."""
    return bayes.fit(
        p.pole[["trial_id", "condition", "m", "a_void"]], p.order, chains=chains, iterations=iterations, warmup=warmup,
        seed=seed, sampler=sampler, progress=progress, cores=cores, spreads_by_condition=spreads_by_condition,
    )  # fmt: skip
