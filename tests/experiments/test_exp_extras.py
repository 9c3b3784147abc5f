"""A command that needs the `analysis` extra names it when a module of it is missing
(the wheel test shows it on a real server-only install: tests/deploy/test_wheel.py)."""

from __future__ import annotations

import pytest

from experiments.analysis.extras import MissingExtra, require_analysis
from experiments.data.schema import InputError


def test_a_missing_module_names_the_extra_and_how_to_install_it() -> None:
    with pytest.raises(MissingExtra) as info:
        require_analysis("hai analyze", ("pymc", "no_such_module_hai_test"))
    message = str(info.value)
    assert "`hai analyze` needs the analysis extra" in message and "no_such_module_hai_test" in message
    assert "pip install 'hai-consideration[analysis]'" in message and "pymc," not in message
    assert isinstance(info.value, InputError)  # the CLI prints it as one line and exits with 2


def test_nothing_is_raised_when_the_extra_is_installed() -> None:
    require_analysis("hai analyze", ("pymc", "arviz", "nutpie"))  # the dev venv has the extra
