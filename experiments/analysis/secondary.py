"""The analysis's secondary outcomes: social-navigation metrics and questionnaire scores.

Navigation metrics get a_void's treatment: a per-trial mean over the trial's analysed
tasks (pole and object tasks alike; a task whose metric is empty is left out), the
per-condition table for all of them, and for the ones selected with ``--metrics`` the
one-way ANOVA, Tukey HSD and the mixed model of per-task values with a random
intercept per participant.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pandas as pd

from experiments.analysis import stats
from experiments.data.instruments import reliability, score_questionnaire, subscale_table
from experiments.data.navigation import TASK_METRICS
from experiments.data.schema import FILES, InputError

UNITS = {c.name: c.unit for c in FILES["tasks.csv"]}


def parse_metrics(spec: str | Sequence[str] | None) -> list[str]:
    """``"min_distance,share_personal"`` (or a list) -> the metric names, checked."""
    if spec is None:
        return []
    names = [m.strip() for m in (spec.split(",") if isinstance(spec, str) else spec) if m.strip()]
    if names == ["all"]:
        return list(TASK_METRICS)
    unknown = [m for m in names if m not in TASK_METRICS]
    if unknown:
        raise InputError(f"--metrics: unknown metric(s) {', '.join(unknown)}; known: all, {', '.join(TASK_METRICS)}")
    return list(dict.fromkeys(names))


def per_trial_metrics(tasks: pd.DataFrame) -> pd.DataFrame:
    """One row per trial: the mean of each navigation metric over its tasks (NaNs skipped)."""
    t = tasks[tasks["phase"] == "trial"]
    present = [m for m in TASK_METRICS if m in t.columns]
    means = t.groupby(["participant_id", "trial"], sort=True)[present].mean()
    cond = t.groupby(["participant_id", "trial"], sort=True)["condition"].first()
    return pd.concat([cond, means], axis=1).reset_index()


def _groups(values: pd.Series, conditions: pd.Series, order: Sequence[str]) -> dict[str, Any]:
    ok = values.notna()
    return {c: values[ok & (conditions == c)].to_numpy(dtype=float) for c in order}


def navigation_outcomes(tasks: pd.DataFrame, order: Sequence[str], selected: Sequence[str]) -> dict[str, Any]:
    """results.json's ``navigation``: the table of every metric and the tests of the selected."""
    pt = per_trial_metrics(tasks)
    table = {m: stats.by_condition(_groups(pt[m], pt["condition"], order)) for m in TASK_METRICS if m in pt.columns}
    tests = {}
    for m in selected:
        res = stats.compare(pt[m], pt["condition"], order)
        res["mixed"] = stats.mixed_model(tasks[tasks["phase"] == "trial"], order, measure=m)
        tests[m] = res
    return {
        "aggregation": "per-trial mean over the trial's analysed tasks (pole and object)",
        "metrics": list(TASK_METRICS),
        "units": {m: UNITS[m] for m in TASK_METRICS},
        "selected": list(selected),
        "by_condition": table,
        "tests": tests,
    }


def questionnaire_outcomes(questionnaire: pd.DataFrame, order: Sequence[str]) -> dict[str, Any]:
    """results.json's ``questionnaire``: subscale scores by condition and Cronbach's alpha,
    recomputed from the answers with the bundled instruments."""
    scored = score_questionnaire(questionnaire)
    items = scored[scored["row_type"] == "item"]
    return {
        "n_submissions": int(items[["participant_id", "trial"]].drop_duplicates().shape[0]),
        "instruments": sorted({x for x in items["instrument"] if x}),
        "subscales": subscale_table(scored, order),
        "reliability": reliability(scored),
        "items": item_tests(questionnaire, order),
        "note": "alpha over all submissions; a participant answers after each trial, so submissions are not independent",
    }


def item_tests(questionnaire: pd.DataFrame, order: Sequence[str]) -> dict[str, Any]:
    """Every numeric item (Likert point, slider value) by condition, tested like the measures.

    One answer per trial is the unit, as a per-trial measure is: per condition n / mean /
    SD, the one-way ANOVA and Tukey HSD, and the mixed model with a random intercept per
    participant (a participant answers after each of their trials). Items in
    questionnaire.csv's order; free text is left out.
    """
    out: dict[str, Any] = {}
    if questionnaire.empty:
        return out
    q = questionnaire.assign(value=pd.to_numeric(questionnaire["answer"], errors="coerce"))
    for item, g in q.groupby("item", sort=False):
        g = g.dropna(subset=["value"])
        if g.empty:
            continue
        res = stats.compare(g["value"], g["condition"], order)
        res["mixed"] = stats.mixed_model(g.rename(columns={"value": "answer_value"}), order, measure="answer_value")
        out[str(item)] = res
    return out
