"""`hai simulate experiment`: the protocol headless, written with the one export writer."""

from __future__ import annotations

import filecmp
from pathlib import Path

import pytest

from experiments.export import read_export
from experiments.simulate import simulate_experiment
from model.params import FieldConfig
from model.protocol import trial_targets


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_experiment(tmp_path_factory.mktemp("sim") / "a", trials_per_condition=(2, 1, 1, 2), seed=5, progress=False)


def test_the_export_reads_back_with_one_participant_per_trial(small: Path) -> None:
    exp = read_export(small)
    assert list(exp.trials["condition"]) == ["psi=0.001"] * 2 + ["psi=0.005", "psi=0.01"] + ["RW"] * 2
    assert exp.trials["participant_id"].is_unique
    assert set(exp.samples["phase"]) == {"trial"}
    assert exp.questionnaire.empty and list(exp.questionnaire.columns)[:5] == ["participant_id", "trial", "condition", "item", "answer"]
    rw = exp.samples[exp.samples["condition"] == "RW"]
    assert rw["psi"].isna().all() and rw["r_c"].isna().all()


def test_ticks_have_no_gaps_and_targets_follow_the_recorded_seed(small: Path) -> None:
    exp = read_export(small)
    for _, trial in exp.trials.iterrows():
        rows = exp.samples[exp.samples["participant_id"] == trial["participant_id"]]
        assert list(rows["tick"]) == list(range(len(rows)))
        tasks = exp.tasks[exp.tasks["participant_id"] == trial["participant_id"]]
        assert list(tasks["target"]) == trial_targets(int(trial["seed"]), FieldConfig())
        assert (tasks["reached"] == 1).all()


def test_same_seed_writes_the_same_files(small: Path, tmp_path: Path) -> None:
    again = simulate_experiment(tmp_path / "b", trials_per_condition=(2, 1, 1, 2), seed=5, progress=False, workers=1)
    for name in ["samples.csv", "tasks.csv", "trials.csv", "participants.csv"]:
        assert filecmp.cmp(small / name, again / name, shallow=False), name
    other = simulate_experiment(tmp_path / "c", trials_per_condition=(2, 1, 1, 2), seed=6, progress=False)
    assert not filecmp.cmp(small / "tasks.csv", other / "tasks.csv", shallow=False)


def test_bad_counts_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="every trial count is 0"):
        simulate_experiment(tmp_path / "z", trials_per_condition=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="counts given"):
        simulate_experiment(tmp_path / "z", trials_per_condition=(1, 2))
    assert not (tmp_path / "z").exists()
