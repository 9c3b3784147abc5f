"""`hai simulate experiment`: the paper's design headless, written with the one export writer."""

from __future__ import annotations

import filecmp
from pathlib import Path

import pytest

from experiments.data.export import read_export
from experiments.simulation.control import still_control
from experiments.simulation.simulate import simulate_experiment, simulate_frames
from model.params import FieldConfig
from model.protocol import trial_targets

COUNTS = (2, 1, 1, 2)


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_experiment(tmp_path_factory.mktemp("sim") / "a", trials_per_condition=COUNTS, seed=5, progress=False)


def test_the_export_reads_back_with_participants_doing_several_trials(small: Path) -> None:
    exp = read_export(small)
    assert sorted(exp.trials["condition"]) == sorted(["psi=0.001"] * 2 + ["psi=0.005", "psi=0.01"] + ["RW"] * 2)
    per_person = exp.trials.groupby("participant_id")["trial"].apply(list)
    assert all(t == list(range(1, len(t) + 1)) for t in per_person)  # trials 1..n of each participant
    assert 2 <= len(per_person) < len(exp.trials)  # fewer participants than trials: real groups
    assert set(exp.samples["phase"]) == {"trial"}
    assert exp.questionnaire.empty and list(exp.questionnaire.columns)[:5] == ["participant_id", "trial", "condition", "item", "answer"]
    rw = exp.samples[exp.samples["condition"] == "RW"]
    assert rw["psi"].isna().all() and rw["r_c"].isna().all()
    assert set(exp.samples["keys"]) <= {"", "W", "WA", "WD", "A", "D"}


def test_ticks_have_no_gaps_and_targets_follow_the_recorded_seed(small: Path) -> None:
    exp = read_export(small)
    for _, trial in exp.trials.iterrows():
        key = (exp.samples["participant_id"] == trial["participant_id"]) & (exp.samples["trial"] == trial["trial"])
        rows = exp.samples[key]
        assert list(rows["tick"]) == list(range(len(rows)))
        tkey = (exp.tasks["participant_id"] == trial["participant_id"]) & (exp.tasks["trial"] == trial["trial"])
        tasks = exp.tasks[tkey]
        assert list(tasks["target"]) == trial_targets(int(trial["seed"]), FieldConfig())
        # A task it cannot finish (a model robot can corner it, docs/MODEL.md) is skipped at the
        # simulation's 60 s cap, as an experimenter would skip it: never reached, never cut short.
        stuck = tasks[tasks["reached"] != 1]
        assert (stuck["end_tick"] - stuck["start_tick"] + 1 >= 1200).all()
        assert len(stuck) <= 1


def test_same_seed_writes_the_same_files(small: Path, tmp_path: Path) -> None:
    again = simulate_experiment(tmp_path / "b", trials_per_condition=COUNTS, seed=5, progress=False, workers=1)
    for name in ["samples.csv", "tasks.csv", "trials.csv", "participants.csv"]:
        assert filecmp.cmp(small / name, again / name, shallow=False), name
    other = simulate_experiment(tmp_path / "c", trials_per_condition=COUNTS, seed=6, progress=False)
    assert not filecmp.cmp(small / "tasks.csv", other / "tasks.csv", shallow=False)


def test_bad_counts_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="every trial count is 0"):
        simulate_experiment(tmp_path / "z", trials_per_condition=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="counts given"):
        simulate_experiment(tmp_path / "z", trials_per_condition=(1, 2))
    assert not (tmp_path / "z").exists()


def test_still_condition_keeps_the_robot_at_home_facing_the_participant(tmp_path: Path) -> None:
    exp = read_export(simulate_experiment(tmp_path / "s", trials_per_condition=[2], conditions=["still"], seed=3, progress=False))
    assert set(exp.trials["condition"]) == {"still"}
    s = exp.samples
    assert (s["rx"] == 0.0).all() and (s["ry"] == 0.0).all() and s["r_c"].isna().all()


@pytest.mark.slow
def test_still_robot_control_avoids_near_the_robot_with_a_clearance() -> None:
    """Must show (issue): closest passing distance per pole task within [0.8, 2.0] m on average, and
    under 30 % of the summed |sin alpha| collected farther than 3 m from the robot. The bounds
    are the issue's; 3 seeds x 10 trials = 240 pole tasks pooled."""
    import pandas as pd

    samples = pd.concat(
        [
            simulate_frames(trials_per_condition=[10], conditions=["still"], seed=s)["samples"].assign(
                participant_id=lambda d, s=s: d["participant_id"] + f"/{s}"
            )
            for s in (1, 2, 3)
        ]
    )
    r = still_control(samples)
    assert r["n_pole_tasks"] == 240
    assert 0.8 <= r["closest_mean"] <= 2.0, r
    assert r["far_share"] < 0.30, r
