"""Which tasks enter the statistics (docs/DATA.md): each inclusion rule on an export that needs it.

The plain synthetic export has every trial done and every task reached, so there the
rules cannot show. Here one trial is aborted (all its tasks reached, so only the trial
rule can leave them out), one pole task of a done trial is skipped by the experimenter,
and one pole task is interrupted by a pause (exp_synth's default).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from experiments.analysis.primary import select_tasks
from experiments.data.export import Export, read_export, write_export
from experiments.data.tasks import build_tasks

KEY = ["participant_id", "trial"]


@pytest.fixture(scope="module")
def mixed_export(small_export: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Export, tuple, tuple, tuple]:
    e = read_export(small_export)
    samples, trials = e.samples.copy(), e.trials.copy()
    in_trial = samples[samples["phase"] == "trial"]
    paused = in_trial[in_trial["event"].fillna("").str.contains("paused")].iloc[0]
    interrupted = (paused["participant_id"], int(paused["trial"]), int(paused["task"]))
    others = trials[(trials["participant_id"] != interrupted[0]) | (trials["trial"] != interrupted[1])]
    aborted = (others.iloc[0]["participant_id"], int(others.iloc[0]["trial"]))
    done_trial = others.iloc[1]
    skipped = (done_trial["participant_id"], int(done_trial["trial"]), 5)  # task 5 is a pole walk in exp_synth
    trials.loc[(trials["participant_id"] == aborted[0]) & (trials["trial"] == aborted[1]), "status"] = "aborted"
    in_task = (
        (samples["participant_id"] == skipped[0])
        & (samples["trial"] == skipped[1])
        & (samples["phase"] == "trial")
        & (samples["task"] == 5)
    )
    hit = in_task & samples["event"].fillna("").str.contains("reached")
    assert hit.sum() == 1
    samples.loc[hit, "event"] = samples.loc[hit, "event"].str.replace("reached", "skipped")
    out = write_export(
        tmp_path_factory.mktemp("inclusion") / "export",
        samples=samples,
        trials=trials,
        participants=e.participants,
        meta=e.meta.model_dump(),
    )
    return read_export(out), aborted, skipped, interrupted


def _has(kept: pd.DataFrame, pid: str, trial: int, task: int | None = None) -> bool:
    m = (kept["participant_id"] == pid) & (kept["trial"] == trial)
    if task is not None:
        m &= kept["task"] == task
    return bool(m.any())


def test_tasks_of_a_trial_that_is_not_done_are_left_out_and_counted(mixed_export) -> None:
    exp, aborted, _, _ = mixed_export
    tasks = build_tasks(exp.samples)
    assert (
        tasks[(tasks["participant_id"] == aborted[0]) & (tasks["trial"] == aborted[1]) & (tasks["phase"] == "trial")]["reached"] == 1
    ).all()
    kept, counts = select_tasks(exp.trials, tasks, exclude_interrupted=False)
    assert not _has(kept, *aborted)
    assert counts["n_trials_in_export"] == 12 and counts["n_trials_analysed"] == 11 and counts["n_trials_not_done"] == 1
    assert set(map(tuple, kept[KEY].drop_duplicates().to_numpy().tolist())) == {
        (p, int(t)) for p, t, s in exp.trials[["participant_id", "trial", "status"]].itertuples(index=False) if s == "done"
    }


def test_a_skipped_task_is_left_out_and_counted(mixed_export) -> None:
    exp, _, skipped, _ = mixed_export
    tasks = build_tasks(exp.samples)
    row = tasks[
        (tasks["participant_id"] == skipped[0])
        & (tasks["trial"] == skipped[1])
        & (tasks["task"] == skipped[2])
        & (tasks["phase"] == "trial")
    ]
    assert len(row) == 1 and int(row["reached"].iloc[0]) == 0
    kept, counts = select_tasks(exp.trials, tasks, exclude_interrupted=False)
    assert not _has(kept, *skipped)
    assert _has(kept, skipped[0], skipped[1], skipped[2] + 1)  # the rest of its trial stays
    assert counts["n_tasks_not_reached"] == 1
    assert (kept["reached"] == 1).all() and (kept["phase"] == "trial").all()
    # 11 done trials of 8 pole and 2 object tasks, less the skipped pole task.
    assert (counts["n_pole_tasks"], counts["n_object_tasks"]) == (11 * 8 - 1, 11 * 2)
    assert len(kept) == 11 * 10 - 1


def test_an_interrupted_task_is_kept_by_default_and_left_out_on_request(mixed_export) -> None:
    exp, _, _, interrupted = mixed_export
    tasks = build_tasks(exp.samples)
    kept, counts = select_tasks(exp.trials, tasks, exclude_interrupted=False)
    assert _has(kept, *interrupted) and counts["n_tasks_interrupted"] == 1 and counts["n_pole_interrupted"] == 1
    without, counts_x = select_tasks(exp.trials, tasks, exclude_interrupted=True)
    assert not _has(without, *interrupted) and len(without) == len(kept) - 1
    assert (
        counts_x["n_tasks_interrupted"] == 1 and counts_x["exclude_interrupted"] and counts_x["n_pole_tasks"] == counts["n_pole_tasks"] - 1
    )


def test_practice_and_familiarization_never_enter(mixed_export) -> None:
    exp, *_ = mixed_export
    tasks = build_tasks(exp.samples)
    assert (tasks["phase"] == "familiarization").any()
    kept, _ = select_tasks(exp.trials, tasks, exclude_interrupted=False)
    assert set(kept["phase"]) == {"trial"}
