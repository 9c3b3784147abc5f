"""The paper's H1 and H3 as the model produces them on `hai simulate experiment --seed 1`.

What does not hold is documented in docs/reproduction/README.md: on this seed Tukey does
not separate psi=0.001 from psi=0.005 (the model predicts a graded effect, see there),
and H2 needs learning, which the simulated participants do not have.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments import stats
from experiments.export import read_export
from experiments.measures import per_trial
from experiments.simulate import PAPER_COUNTS, simulate_experiment

ORDER = ["psi=0.001", "psi=0.005", "psi=0.01", "RW"]


@pytest.fixture(scope="module")
def per_trial_seed1(tmp_path_factory: pytest.TempPathFactory):
    out = simulate_experiment(tmp_path_factory.mktemp("repro") / "seed1", trials_per_condition=PAPER_COUNTS, seed=1, progress=False)
    return per_trial(read_export(Path(out)).tasks)


def _pairs(result: dict) -> dict[tuple[str, str], dict]:
    return {(t["a"], t["b"]): t for t in result["tukey"]}


def test_h1_low_psi_inhibits_the_walk_to_the_pole_most(per_trial_seed1) -> None:
    r = stats.compare(per_trial_seed1["a_void"], per_trial_seed1["condition"], ORDER)
    means = {c: r["by_condition"][c]["mean"] for c in ORDER}
    assert [r["by_condition"][c]["n"] for c in ORDER] == list(PAPER_COUNTS)
    assert max(means, key=means.get) == "psi=0.001"
    assert means["psi=0.001"] > means["psi=0.005"] > means["psi=0.01"] > means["RW"]
    assert r["anova"]["p"] < 0.05
    pairs = _pairs(r)
    for other in ["psi=0.01", "RW"]:
        t = pairs[("psi=0.001", other)]
        assert t["diff"] < 0 and t["p_adj"] < 0.05, other  # diff = mean(b) - mean(a)


def test_h3_the_random_walker_makes_the_approach_longest(per_trial_seed1) -> None:
    r = stats.compare(per_trial_seed1["movement"], per_trial_seed1["condition"], ORDER)
    means = {c: r["by_condition"][c]["mean"] for c in ORDER}
    assert max(means, key=means.get) == "RW"
    assert r["anova"]["p"] < 0.05
    pairs = _pairs(r)
    for model_robot in ORDER[:3]:
        t = pairs[(model_robot, "RW")]
        assert t["diff"] > 0 and t["p_adj"] < 0.05


def test_per_trial_spreads_are_a_few_hundredths(per_trial_seed1) -> None:
    sd = per_trial_seed1.groupby("condition")["a_void"].std()
    assert ((sd > 0.01) & (sd < 0.15)).all(), sd.to_dict()
