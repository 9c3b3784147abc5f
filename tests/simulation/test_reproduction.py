"""The paper's design simulated on seed 1, analysed as `hai analyze` does (no MCMC here).

What holds over seeds, and in what share of them, is in docs/reproduction/README.md from
`hai simulate sweep`; this checks the structure and the two findings that hold in every
seed of that sweep (H1's highest a_void for psi=0.001, H3's longest approach under RW).
"""

from __future__ import annotations

import pytest

from experiments.analysis import stats
from experiments.data.measures import per_trial
from experiments.data.schema import is_pole_target
from experiments.data.tasks import build_tasks
from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS
from experiments.simulation.simulate import simulate_frames

ORDER = list(PAPER_CONDITIONS)


@pytest.fixture(scope="module")
def seed1():
    sim = simulate_frames(trials_per_condition=PAPER_COUNTS, seed=1, workers=2)
    tasks = build_tasks(sim["samples"])
    return tasks, per_trial(tasks)


def test_the_mixed_model_groups_are_the_23_participants(seed1) -> None:
    tasks, trials = seed1
    assert [int((trials["condition"] == c).sum()) for c in ORDER] == list(PAPER_COUNTS)
    pole = tasks[tasks["target"].map(is_pole_target).astype(bool) & tasks["a_void"].notna()]
    mixed = stats.mixed_model(pole, ORDER)
    assert mixed["n_groups"] == 23
    assert mixed["n_obs"] == 54 * 8


def test_h1_and_h3_on_seed_1(seed1) -> None:
    _, trials = seed1
    avoid = stats.compare(trials["a_void"], trials["condition"], ORDER)["by_condition"]
    move = stats.compare(trials["movement"], trials["condition"], ORDER)["by_condition"]
    assert max(ORDER, key=lambda c: avoid[c]["mean"]) == "psi=0.001"
    assert max(ORDER, key=lambda c: move[c]["mean"]) == "RW"
