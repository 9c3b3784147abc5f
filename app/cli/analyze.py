"""``hai analyze``: the thin command over ``experiments.analysis.analyze.run_analysis``."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import typer

HELP = (
    "Analyse an export folder as in the paper (docs/DATA.md).\n\n"
    "Reads EXPORT_DIR (samples.csv, tasks.csv, trials.csv, questionnaire.csv, participants.csv, meta.json), "
    "recomputes the tasks from samples.csv and checks them against tasks.csv, then computes a_void and movement "
    "per trial, one-way ANOVAs with Cohen's f and Tukey HSD, a linear mixed model, and the hierarchical Bayesian "
    "regression of a_void on the movement index (paper Eq. 8-10); then the social-navigation metrics per condition "
    "(tested like a_void for those named by --metrics) and the questionnaire's subscale scores with Cronbach's alpha. Writes OUT/report.html (figures inline), "
    "OUT/results.json, per_trial.csv, tasks_analysed.csv and figures/*.png.\n\n"
    "--iter counts warm-up too (Stan's convention): the defaults keep 4 x 5,000 = 20,000 draws. "
    "Bad input prints one message and exits with code 2, leaving OUT untouched."
)


def analyze(
    export_dir: Annotated[Path, typer.Argument(help="Export folder to analyse.", show_default=False)],
    out: Annotated[Path, typer.Option("--out", help="Folder for report.html, results.json and figures.", show_default=False)],
    chains: Annotated[int, typer.Option("--chains", help="MCMC chains.")] = 4,
    iterations: Annotated[int, typer.Option("--iter", help="Iterations per chain, warm-up included.")] = 10_000,
    warmup: Annotated[int, typer.Option("--warmup", help="Warm-up iterations per chain (discarded).")] = 5_000,
    seed: Annotated[int, typer.Option("--seed", help="Random seed of the sampler.")] = 1,
    exclude_interrupted: Annotated[
        bool, typer.Option("--exclude-interrupted", help="Leave out tasks interrupted by a pause (they are counted either way).")
    ] = False,
    sampler: Annotated[str, typer.Option("--sampler", help="NUTS implementation: nutpie or pymc.")] = "nutpie",
    progress: Annotated[
        bool, typer.Option("--progress/--no-progress", help="Show the sampler's progress bar and stage messages (stderr).")
    ] = True,
    metrics: Annotated[
        str,
        typer.Option(
            "--metrics",
            help="Navigation metrics to test like a_void (ANOVA, Tukey, mixed model), comma-separated, or 'all'; "
            "e.g. min_distance,share_personal. The per-condition table shows every metric either way.",
        ),
    ] = "",
    fits: Annotated[
        Path | None, typer.Option("--fits", help="fits.csv of `hai fit`: adds the fitted participant parameters per condition.")
    ] = None,
    include_pilot: Annotated[
        bool, typer.Option("--include-pilot", help="Analyse pilot participants too (participants.csv pilot = 1); left out by default.")
    ] = False,
) -> None:
    from experiments.analysis.analyze import run_analysis  # heavy imports only when the command runs
    from experiments.data.schema import InputError

    try:
        results = run_analysis(
            export_dir, out, chains=chains, iter=iterations, warmup=warmup, seed=seed,
            exclude_interrupted=exclude_interrupted, sampler=sampler, progress=progress, metrics=metrics, fits=fits, include_pilot=include_pilot,
            log=(lambda msg: typer.echo(msg, err=True)) if progress else None,
            command=shlex.join(
                ["hai", "analyze", str(export_dir), "--out", str(out), "--chains", str(chains), "--iter", str(iterations),
                 "--warmup", str(warmup), "--seed", str(seed), "--sampler", sampler]
                + (["--exclude-interrupted"] if exclude_interrupted else []) + (["--metrics", metrics] if metrics else [])
                + (["--fits", str(fits)] if fits else [])
            ),  # the command that reproduces this run, every option spelled out
        )  # fmt: skip
    except InputError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(code=2) from None
    a, m = results["avoid"]["anova"], results["movement"]["anova"]

    def fmt(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.2f}"

    typer.echo(f"a_void:   F({a['df_between']},{a['df_within']}) = {fmt(a['F'])}, f = {fmt(a['cohens_f'])}")
    typer.echo(f"movement: F({m['df_between']},{m['df_within']}) = {fmt(m['F'])}, f = {fmt(m['cohens_f'])}")
    for cond, b in results["bayes"].items():
        typer.echo(f"P(mu1 > 0 | {cond}) = {100 * b['p_mu1_positive']:.1f} %")
    for name, res in results["navigation"]["tests"].items():
        x = res["anova"]
        typer.echo(f"{name}: F({x['df_between']},{x['df_within']}) = {fmt(x['F'])}, f = {fmt(x['cohens_f'])}")
    for w in results["warnings"]:
        typer.echo(f"warning: {w['message']}", err=True)
    typer.echo(f"wrote {out / 'report.html'} and {out / 'results.json'} in {results['timing']['total_seconds']:.1f} s")


def register(app: typer.Typer) -> None:
    """Add the ``analyze`` command to the root CLI."""
    app.command("analyze", help=HELP)(analyze)
