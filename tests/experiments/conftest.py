"""Shared fixtures: small synthetic exports written by tests/experiments/exp_synth.py."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from experiments.data.export import read_export

sys.path.insert(0, str(Path(__file__).resolve().parent))

import exp_synth as synth

SMALL = {"psi=0.001": 3, "psi=0.005": 3, "psi=0.01": 3, "RW": 3}


@pytest.fixture(scope="session")
def small_export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """12 trials (3 per paper condition), 4 participants, one pause in trial 1's task 4.

    Session-scoped and read-only: copy it (``export_copy``) before changing anything.
    """
    return synth.make_export(tmp_path_factory.mktemp("small") / "export", SMALL, seed=3)


@pytest.fixture
def export_copy(small_export: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "export"
    shutil.copytree(small_export, dst)
    return dst


@pytest.fixture
def frames(small_export: Path) -> dict:
    """The small export's tables, as the format writers take them."""
    e = read_export(small_export)
    return {
        "samples": e.samples,
        "trials": e.trials,
        "participants": e.participants,
        "questionnaire": e.questionnaire,
        "meta": e.meta.model_dump(),
    }
