"""`hai resimulate`: re-run every logged trial's robot from the log and compare (experiments/simulation/resimulate.py)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from app.cli.common import fail
from app.cli.logsource import open_log


def resimulate(
    source: Path = typer.Argument(..., help="export folder, or a data folder (its live database)", show_default=False),
    as_json: bool = typer.Option(False, "--json", help='last line: {"trials", "mismatched", "max_abs_dev"}'),
) -> None:
    """Re-run each trial's robot tick by tick from the logged poses, seed and condition.

    Prints the largest deviation per trial and per column; exits 0 when every trial
    matches (within 1e-9), 1 on a mismatch, 2 on bad input.
    """
    from experiments.simulation.resimulate import CHECKED, TOLERANCE, ResimulationError, resimulate as run, summary

    log = open_log(source)
    try:
        checks = run(log.samples, log.trials, log.config)
    except (ResimulationError, ValueError) as e:
        fail(str(e))
    if not checks:
        fail(f"{log.source}: no trial rows to re-simulate")
    typer.echo(f"re-simulated {len(checks)} trials of {log.source}; tolerance {TOLERANCE:g}")
    typer.echo(f"{'participant':<14}{'trial':>6}  {'condition':<12}{'rows':>7}{'max |dev|':>12}  {'column':<10}result")
    for c in checks:
        verdict = "ok" if c.matches else "MISMATCH"
        note = f" ({c.restarts} restart{'s' * (c.restarts != 1)})" if c.restarts else ""
        typer.echo(
            f"{c.participant_id:<14}{c.trial:>6}  {c.condition:<12}{c.rows:>7}{c.max_abs_dev:>12.3g}  {c.worst_column:<10}{verdict}{note}"
        )
        for p in c.problems[:5]:
            typer.echo(f"    {p}")
    typer.echo("largest deviation per column: " + ", ".join(f"{col} {max(c.max_dev[col] for c in checks):.3g}" for col in CHECKED))
    result = summary(checks)
    if as_json:
        typer.echo(json.dumps(result))
    raise typer.Exit(1 if result["mismatched"] else 0)


def register(app: typer.Typer) -> None:
    app.command("resimulate")(resimulate)
