"""`hai fit`: each trial's and each participant's c0 and psi from their paths (experiments/fitting/fit.py, fit_pool.py, docs/FIT.md)."""

from __future__ import annotations

import os
from pathlib import Path

import typer

from app.cli.common import fail
from app.cli.logsource import open_log


def fit(
    source: Path = typer.Argument(..., help="export folder, or a data folder (its live database)", show_default=False),
    out: Path = typer.Option(..., "--out", help="folder for fits.csv and figures/ (created)"),
    draws: int = typer.Option(3, "--ppc-draws", min=0, max=50, help="paths simulated from each fit for its figure (0: no figures)"),
    workers: int = typer.Option(0, "--workers", min=0, help="processes (0: all cores)"),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
) -> None:
    """Fit (psi, c0) per trial and per participant (their trials pooled) with 90 % intervals; write OUT/fits.csv,
    OUT/fits_participants.csv and OUT/figures/fit-<id>-trial<N>.png."""
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    from experiments.fitting.fit import FitSettings, fit_export
    from experiments.fitting.fit_pool import participant_table

    log = open_log(source)
    if not (log.samples["phase"] == "trial").any():
        fail(f"{log.source}: no trial rows to fit")
    n = workers or os.cpu_count() or 1
    settings = FitSettings()
    table, fits = fit_export(log.samples, log.trials, settings, progress=progress, workers=n)
    try:
        (out / "figures").mkdir(parents=True, exist_ok=True)
    except OSError as e:
        fail(f"{out}: {e.strerror or e}")
    table.to_csv(out / "fits.csv", index=False)
    people = participant_table(fits, settings)
    people.to_csv(out / "fits_participants.csv", index=False)
    if draws:
        from experiments.fitting.fit_figures import figure_job

        rows = log.samples[log.samples["phase"] == "trial"]
        groups = {k: g for k, g in rows.groupby(["participant_id", "trial"], sort=False)}
        jobs = [
            (
                t,
                groups[(t["participant_id"], int(t["trial"]))],
                log.config,
                fits[(t["participant_id"], int(t["trial"]))],
                draws,
                out / "figures",
            )
            for t in log.trials.to_dict("records")
            if (t["participant_id"], int(t["trial"])) in fits
        ]
        with ProcessPoolExecutor(n) as pool:
            list(tqdm(pool.map(figure_job, jobs), total=len(jobs), desc="posterior-predictive figures", disable=not progress))
    typer.echo(
        f"wrote {out / 'fits.csv'} ({len(table)} trials, {len(fits)} fitted), {out / 'fits_participants.csv'} "
        f"({len(people)} participants) and {len(fits) if draws else 0} figures"
    )


def register(app: typer.Typer) -> None:
    app.command("fit")(fit)
