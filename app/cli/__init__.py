"""The command line, `hai`: one module per command group, each with a `register(app)`.

serve      `hai serve`                       data       `hai participant add|list`, `hai export`
simulate   `hai simulate figures|experiment` bench      `hai bench model|server|load`
(`hai analyze` is registered by app.cli.analyze)
"""

from app.cli.main import app, main

__all__ = ["app", "main"]
