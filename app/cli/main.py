"""`hai`: the one command line of the platform. Each command group is one module of app/cli."""

from __future__ import annotations

import typer

from app.cli import analyze, bench, data, fit, replay, resimulate, serve, simulate, study

app = typer.Typer(help="Spatial human-robot interaction lab: serve, simulate, analyze, benchmark.", no_args_is_help=True)

# The order of `hai --help`.
simulate.register(app)
bench.register(app)
serve.register(app)
data.register(app)
study.register(app)
analyze.register(app)
resimulate.register(app)
replay.register(app)
fit.register(app)


def main() -> None:
    app()
