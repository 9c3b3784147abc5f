"""`hai`: the one command line of the platform. Each group lives beside what it drives."""

from __future__ import annotations

import typer

from app import cli_model, cli_server
from experiments import cli_analyze

app = typer.Typer(help="Spatial human-robot interaction lab: serve, simulate, analyze, benchmark.", no_args_is_help=True)
simulate = typer.Typer(help="Run the model headless: the paper's figures and whole simulated experiments.", no_args_is_help=True)
bench = typer.Typer(help="Measure speed against targets; the last line printed is one JSON object with --json.", no_args_is_help=True)
app.add_typer(simulate, name="simulate")
app.add_typer(bench, name="bench")

cli_model.register(simulate, bench)
cli_server.register(app, bench)
cli_analyze.register(app)


def main() -> None:
    app()
