"""The `analysis` extra (pyproject.toml): the Bayesian regression's and the sweeps' stack,
left out of a server-only install (`pip install hai-consideration`). A command that needs
it checks first and names the extra, instead of failing on an import deep inside."""

from __future__ import annotations

from importlib.util import find_spec

from experiments.data.schema import InputError

INSTALL_HINT = "pip install 'hai-consideration[analysis]'"


class MissingExtra(InputError):
    """A command needs modules of an extra that is not installed."""


def require_analysis(command: str, modules: tuple[str, ...]) -> None:
    """Raise MissingExtra naming the extra and the missing modules, if any of `modules` is absent."""
    missing = [m for m in modules if find_spec(m) is None]
    if missing:
        raise MissingExtra(
            f"`{command}` needs the analysis extra ({', '.join(missing)} not installed): {INSTALL_HINT}"
            " (a checkout's `make serve` or `make test` installs it)"
        )
