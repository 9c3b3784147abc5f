"""`hai simulate ...` and `hai bench model`: the model run headless."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from experiments.simulate import PAPER_CONDITIONS, PAPER_COUNTS


def _counts(value: str) -> list[int]:
    try:
        counts = [int(v) for v in value.split(",")]
    except ValueError:
        raise typer.BadParameter(f"expected {len(PAPER_CONDITIONS)} comma-separated integers, e.g. 11,16,14,13; got {value!r}")
    if len(counts) != len(PAPER_CONDITIONS) or any(c < 0 for c in counts):
        raise typer.BadParameter(
            f"expected {len(PAPER_CONDITIONS)} counts >= 0 for psi=0.001, psi=0.005, psi=0.01, RW; got {value!r}"
        )
    return counts


def register(simulate: typer.Typer, bench: typer.Typer) -> None:
    @simulate.command("figures")
    def figures(out: Path = typer.Option(..., "--out", help="folder for the PNGs and simulation.json")) -> None:
        """Reproduce the paper's Fig. 2 and Figs. 8-9 (SPEC §3.6) and write simulation.json."""
        from experiments.sim_figures import make_figures

        summary = make_figures(out)
        for kind, rows in summary.items():
            typer.echo(f"{kind}:")
            for cond, vals in rows.items():
                typer.echo("  " + cond.ljust(10) + "  ".join(f"{k} {v:.3f}" for k, v in vals.items() if v is not None))
        typer.echo(f"wrote {out}/fig2_behaviour.png, fig8_reject.png, fig9_approach.png, simulation.json")

    @simulate.command("experiment")
    def experiment(
        out: Path = typer.Option(..., "--out", help="export folder to write (SPEC §5 files)"),
        trials_per_condition: str = typer.Option(
            ",".join(map(str, PAPER_COUNTS)), help="trials for psi=0.001, psi=0.005, psi=0.01, RW (the paper's by default)"
        ),
        seed: int = typer.Option(1, help="master seed: the same seed writes the same files"),
        overwrite: bool = typer.Option(False, help="replace OUT if it is not empty"),
    ) -> None:
        """Run the paper's protocol headless with simulated participants, one per trial."""
        from experiments.simulate import simulate_experiment

        counts = _counts(trials_per_condition)
        try:
            path = simulate_experiment(out, trials_per_condition=counts, seed=seed, overwrite=overwrite)
        except (FileExistsError, ValueError) as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(2)
        typer.echo(f"wrote {sum(counts)} simulated trials to {path}")

    @bench.command("model")
    def bench_model(as_json: bool = typer.Option(False, "--json", help="print one JSON line last")) -> None:
        """Time one robot tick, the grid search against a plain loop, and a simulated trial."""
        from app.bench_model import TARGETS, run

        result = run()
        if not as_json:
            typer.echo(f"{'measure':<24}{'value':>12}{'target':>12}")
            for k, v in result.items():
                target = TARGETS.get(k)
                sign = "<=" if k == "tick_us_p99" else ">="
                typer.echo(f"{k:<24}{v!s:>12}{(sign + ' ' + str(target)) if target else '':>12}")
        typer.echo(json.dumps(result) if as_json else "")
