"""tasks.csv derived from samples alone (docs/DATA.md) on a hand-made samples frame."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from experiments.data.schema import SAMPLE_COLUMNS, TASK_COLUMNS, TASK_EXTRA_COLUMNS, ExportError
from experiments.data.tasks import build_tasks, compare_tasks


def _row(task: int, target: str, tick: int, px: float, py: float, event: str = "", tx: float = 7.0, ty: float = 0.0) -> dict:
    row = {c: np.nan for c in SAMPLE_COLUMNS}
    row.update(
        participant_id="P1", trial=1, condition="psi=0.01", psi=0.01, phase="trial", task=task, target=target,
        target_x=tx, target_y=ty, tick=tick, t=tick * 0.05, wall_time=1000.0 + tick * 0.05, px=px, py=py,
        keys="W", event=event,
    )  # fmt: skip
    return row


def _samples() -> pd.DataFrame:
    rows = [
        # Task 1, a pole: 5 rows straight along +x at 0.06 m/tick; tick 3 missed by the loop.
        _row(1, "pole:4", 0, 0.00, 0.0, "task_start"),
        _row(1, "pole:4", 1, 0.06, 0.0),
        _row(1, "pole:4", 2, 0.12, 0.0),
        _row(1, "pole:4", 4, 0.24, 0.0),
        _row(1, "pole:4", 5, 0.30, 0.0, "reached"),
        # Task 2, the object: a pause after tick 7; the row after it (resumed) jumps 1 m.
        _row(2, "object", 6, 0.30, 0.0, "task_start", tx=0.3, ty=3.0),
        _row(2, "object", 7, 0.30, 0.5, "paused", tx=0.3, ty=3.0),
        _row(2, "object", 8, 0.30, 1.5, "resumed;focus_gained", tx=0.3, ty=3.0),
        _row(2, "object", 9, 0.30, 2.0, "reached", tx=0.3, ty=3.0),
        # Task 3, a pole the experimenter skipped: never reached.
        _row(3, "pole:1", 10, 0.30, 2.0, "task_start", tx=-7.0),
        _row(3, "pole:1", 11, 0.30, 2.0, "skipped", tx=-7.0),
    ]
    # Shuffled on purpose: build_tasks must not rely on the input order.
    return pd.DataFrame(rows, columns=list(SAMPLE_COLUMNS)).sample(frac=1.0, random_state=1)


def test_build_tasks_from_a_hand_made_samples_frame() -> None:
    t = build_tasks(_samples())
    assert list(t.columns) == [*TASK_COLUMNS, *TASK_EXTRA_COLUMNS]
    assert list(t["task"]) == [1, 2, 3]
    t = t.set_index("task")
    # Ticks span 0..5 (tick 3 missed still advances active time): 6 periods of 50 ms.
    assert (t.loc[1, "start_tick"], t.loc[1, "end_tick"]) == (0, 5)
    assert t.loc[1, "duration"] == pytest.approx(0.30)
    assert t.loc[1, "path_length"] == pytest.approx(0.30)
    assert t.loc[1, "a_void"] == pytest.approx(0.0, abs=1e-12)
    assert t.loc[1, "interrupted"] == 0 and t.loc[1, "reached"] == 1
    # The step into the resumed row (1 m) is not walked: 0.5 + 0.5.
    assert t.loc[2, "duration"] == pytest.approx(0.20)
    assert t.loc[2, "path_length"] == pytest.approx(1.0)
    assert math.isnan(t.loc[2, "a_void"])
    assert t.loc[2, "interrupted"] == 1 and t.loc[2, "reached"] == 1
    assert t.loc[3, "reached"] == 0 and t.loc[3, "interrupted"] == 0
    assert math.isnan(t.loc[3, "a_void"])  # it never moved
    assert t.loc[2, "condition"] == "psi=0.01" and t.loc[2, "target"] == "object"


def test_paused_alone_marks_a_task_interrupted() -> None:
    s = _samples()
    s.loc[s["event"] == "resumed;focus_gained", "event"] = ""
    t = build_tasks(s).set_index("task")
    assert t.loc[2, "interrupted"] == 1
    assert t.loc[2, "path_length"] == pytest.approx(2.0)  # without `resumed` the jump counts


def test_compare_tasks_names_the_disagreeing_task() -> None:
    t = build_tasks(_samples())
    compare_tasks(t, t.copy())
    bad = t.copy()
    bad.loc[bad["task"] == 2, "path_length"] *= 1 + 1e-5
    with pytest.raises(ExportError, match=r"participant P1, trial 1, phase trial, task 2: path_length"):
        compare_tasks(t, bad)
    ok = t.copy()
    ok.loc[ok["task"] == 2, "path_length"] *= 1 + 1e-7
    compare_tasks(t, ok)
    with pytest.raises(ExportError, match="no row for participant P1, trial 1, phase trial, task 3"):
        compare_tasks(t, t[t["task"] != 3])


def test_compare_tasks_checks_the_navigation_metrics_when_tasks_csv_has_them() -> None:
    from experiments.data.navigation import TASK_METRICS

    expected = build_tasks(_samples())
    old_style = expected.drop(columns=list(TASK_METRICS))  # an export written before the metrics existed
    compare_tasks(expected, old_style)
    edited = expected.copy()
    edited.loc[edited["task"] == 1, "p_speed_max"] = 9.0
    with pytest.raises(ExportError, match="task 1: p_speed_max is 9.0 in tasks.csv but 1.2"):
        compare_tasks(expected, edited)
