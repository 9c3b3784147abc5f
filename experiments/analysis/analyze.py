"""The analysis pipeline behind ``hai analyze`` (docs/DATA.md): export in, report and results out.

Everything is built in a hidden sibling of ``out_dir`` and moved in at the end, so an
error leaves ``out_dir`` as it was.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.analysis import bayes, checks, figures, fit_report, repeated, report, secondary, stats
from experiments.analysis.extras import require_analysis
from experiments.analysis.primary import paper_fit, primary
from experiments.data.export import Export, read_export
from experiments.data.schema import InputError
from experiments.data.tasks import build_tasks, compare_tasks

FIGURES_DIR = "figures"


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return [_jsonable(v) for v in o.tolist()]
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    return o


def without_pilots(exp: Export) -> tuple[Export, list[str]]:
    """The export without its pilot participants (participants.csv ``pilot`` = 1), and their IDs."""
    parts = exp.participants
    if "pilot" not in parts.columns:
        return exp, []
    pilot = parts["pilot"].fillna(0).astype(float) == 1
    ids = sorted(parts.loc[pilot, "participant_id"].astype(str))
    if not ids:
        return exp, []
    keep = set(parts.loc[~pilot, "participant_id"].astype(str))
    if not keep or exp.trials["participant_id"].astype(str).isin(keep).sum() == 0:
        raise InputError(f"every participant with trials is a pilot ({len(ids)}); pass --include-pilot to analyse them")

    def only(df: pd.DataFrame) -> pd.DataFrame:
        return df[~df["participant_id"].astype(str).isin(ids)].reset_index(drop=True)

    return replace(exp, samples=only(exp.samples), tasks=only(exp.tasks), trials=only(exp.trials),
                   participants=only(parts), questionnaire=only(exp.questionnaire)), ids  # fmt: skip


def _move_into(tmp: Path, out: Path) -> None:
    if not out.exists():
        os.rename(tmp, out)
        return
    if not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder")
    for p in tmp.iterdir():
        dst = out / p.name
        if p.is_dir():
            if dst.exists():
                shutil.rmtree(dst)
            os.rename(p, dst)
        else:
            os.replace(p, dst)
    tmp.rmdir()


def run_analysis(
    export_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    chains: int = 4,
    iter: int = 10_000,
    warmup: int = 5_000,
    seed: int = 1,
    exclude_interrupted: bool = False,
    sampler: str = "nutpie",
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    metrics: str | Sequence[str] | None = None,
    command: str | None = None,
    fits: str | os.PathLike[str] | None = None,
    include_pilot: bool = False,
) -> dict[str, Any]:
    """Run the analysis of docs/DATA.md on an export folder; write OUT/report.html, results.json, per_trial.csv,
    tasks_analysed.csv and figures/*.png; return the results dict.

    ``metrics`` (``--metrics``) selects navigation metrics for a_void's tests (ANOVA,
    Tukey, mixed model); the per-condition table covers all of them either way.

    ``command`` is recorded in results.json's provenance (the CLI passes its command line).

    Raises InputError (ExportError for the data) on any bad input, before writing and
    before the first ``log`` message, so that an error is the only thing a user sees.
    """
    say = log or (lambda _msg: None)
    t_start = time.perf_counter()
    selected = secondary.parse_metrics(metrics)
    bayes.check_mcmc_settings(chains, iter, warmup)
    if sampler not in bayes.SAMPLERS:
        raise InputError(f"--sampler must be one of {', '.join(bayes.SAMPLERS)}, got {sampler!r}")
    require_analysis("hai analyze", ("pymc", "arviz") + (("nutpie",) if sampler == "nutpie" else ()))
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder")

    fitted = fit_report.read_fits(fits) if fits is not None else None
    exp = read_export(export_dir)
    pilots: list[str] = []
    if not include_pilot:
        exp, pilots = without_pilots(exp)
    recomputed = build_tasks(exp.samples)
    compare_tasks(recomputed, exp.tasks)
    core = primary(exp.trials, recomputed, exclude_interrupted=exclude_interrupted)
    tasks, trials, order, avoid, movement = core.tasks, core.trials, core.order, core.avoid, core.movement
    pole = core.pole.copy()
    inclusion = {**core.inclusion, "n_pilot_participants_left_out": len(pilots)}
    t_read = time.perf_counter()

    say(
        f"export ok: {inclusion['n_trials_analysed']} trials, {inclusion['n_pole_tasks']} pole and "
        f"{inclusion['n_object_tasks']} object tasks, {inclusion['n_tasks_interrupted']} interrupted"
        + (" (left out)" if exclude_interrupted else " (kept)")
    )
    mixed = stats.mixed_model(pole, order)
    navigation = secondary.navigation_outcomes(tasks, order, selected)
    questionnaire = secondary.questionnaire_outcomes(exp.questionnaire, order)
    t_stats = time.perf_counter()
    say(f"Bayesian model: compiling (the first run on a machine takes longest), then {chains} x {iter} iterations")

    fit = paper_fit(core, chains=chains, iterations=iter, warmup=warmup, seed=seed, sampler=sampler, progress=progress)
    pole["order"] = pole["trial"].astype(int) - 1
    fit_rm = bayes.fit(
        pole[["trial_id", "participant_id", "condition", "m", "a_void", "order"]], order, chains=chains, iterations=iter,
        warmup=warmup, seed=seed, sampler=sampler, progress=progress, **bayes.REPEATED,
    )  # fmt: skip
    rm = {
        "avoid": repeated.per_trial_mixed(trials, order, "a_void"),
        "movement": repeated.per_trial_mixed(trials, order, "movement"),
        "task": repeated.per_task_nested(pole, order, "a_void"),
        "bayes": fit_rm.summary,
        "bayes_mcmc": fit_rm.mcmc,
    }
    rm["disagreements"] = repeated.disagreements({"avoid": avoid, "movement": movement, "bayes": fit.summary, "mixed": mixed}, rm)
    t_bayes = time.perf_counter()
    say(f"sampled in {fit.mcmc['sample_seconds']:.1f} s after {fit.mcmc['compile_seconds']:.1f} s compiling; drawing figures")

    samples_trial = exp.samples[exp.samples["phase"] == "trial"]
    pngs = {
        "trajectories": figures.to_png(figures.trajectories(samples_trial, tasks, order)),
        "avoid": figures.to_png(
            figures.per_condition(trials, "a_void", order, "a_void (per-trial mean)", report.PAPER["avoid"]["by_condition"])
        ),
        "movement": figures.to_png(
            figures.per_condition(
                trials, "movement", order, "movement to the object [m] (per-trial mean)", report.PAPER["movement"]["by_condition"]
            )
        ),
        "avoid_index": figures.to_png(figures.avoid_vs_index(pole, fit.curves, order)),
        "posterior": figures.to_png(figures.posterior_intervals(fit.summary, order)),
    }
    t_fig = time.perf_counter()

    results: dict[str, Any] = {
        "avoid": avoid,
        "movement": movement,
        "bayes": fit.summary,
        "mixed": mixed,
        "mcmc": fit.mcmc,
        "repeated": rm,
        "conditions": order,
        "inclusion": inclusion,
        "warnings": checks.warnings(fit.mcmc, inclusion, exp.trials),
        "provenance": checks.provenance(
            command
            if command is not None
            else (
                f"experiments.analysis.analyze.run_analysis({str(export_dir)!r}, {str(out_dir)!r}, chains={chains}, iter={iter}, "
                f"warmup={warmup}, seed={seed}, exclude_interrupted={exclude_interrupted}, sampler={sampler!r}, metrics={metrics!r})"
            )
        ),
        "navigation": navigation,
        "questionnaire": questionnaire,
        "input": {
            "export_dir": str(Path(export_dir).resolve()),
            "config_hash": exp.meta.config_hash,
            "software_version": exp.meta.software_version,
            "export_time": exp.meta.export_time,
        },
        "timing": {
            "read_seconds": t_read - t_start,
            "stats_seconds": t_stats - t_read,
            "bayes_seconds": t_bayes - t_stats,
            "figures_seconds": t_fig - t_bayes,
            "total_seconds": time.perf_counter() - t_start,
        },
    }
    if fitted is not None:
        results["fits"] = fit_report.by_condition(fitted, order)
    results = _jsonable(results)
    html_text = report.render(results, pngs)

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        (tmp / "report.html").write_text(html_text, encoding="utf-8")
        (tmp / "results.json").write_text(json.dumps(results, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        nav_trials = secondary.per_trial_metrics(tasks).drop(columns="condition")
        trials.merge(nav_trials, on=["participant_id", "trial"], how="left").to_csv(
            tmp / "per_trial.csv", index=False, na_rep="", lineterminator="\n"
        )
        tasks.to_csv(tmp / "tasks_analysed.csv", index=False, na_rep="", lineterminator="\n")
        (tmp / FIGURES_DIR).mkdir()
        for name, png in pngs.items():
            (tmp / FIGURES_DIR / f"{name}.png").write_bytes(png)
        _move_into(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return results
