"""The command line, `hai`: one module per command group, each with a `register(app)`.

serve      `hai serve`                       data       `hai participant add|list`, `hai export`
simulate   `hai simulate figures|experiment` bench      `hai bench model|server|load`
analyze    `hai analyze`                     study      `hai study add|list|show|edit|...`
"""

from app.cli.main import app, main

__all__ = ["app", "main"]
