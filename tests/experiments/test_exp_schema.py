"""Condition labels, the event vocabulary and the config hash (docs/DATA.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from experiments.data.schema import (
    PARTICIPANT_COLUMNS,
    QUESTIONNAIRE_COLUMNS,
    SAMPLE_COLUMNS,
    TASK_COLUMNS,
    TRIAL_COLUMNS,
    config_hash,
    sort_conditions,
    split_events,
)
from model.condition import Condition


def test_columns_are_in_spec_order() -> None:
    assert SAMPLE_COLUMNS[:4] == ("participant_id", "trial", "condition", "psi")
    assert SAMPLE_COLUMNS[-2:] == ("keys", "event") and len(SAMPLE_COLUMNS) == 25
    assert TASK_COLUMNS[-3:] == ("path_length", "a_void", "interrupted") and len(TASK_COLUMNS) == 13
    assert TRIAL_COLUMNS[-4:] == ("n_tasks_done", "n_pauses", "n_focus_lost", "missed_ticks") and len(TRIAL_COLUMNS) == 14
    assert QUESTIONNAIRE_COLUMNS == ("participant_id", "trial", "condition", "item", "answer")
    assert PARTICIPANT_COLUMNS == ("participant_id", "external_id", "age", "gender", "note", "created_at")


@pytest.mark.parametrize(
    ("psi", "label"),
    [(0.001, "psi=0.001"), (0.005, "psi=0.005"), (0.01, "psi=0.01"), (np.float64(0.01), "psi=0.01"), (-0.01, "psi=-0.01"),
     (1e-05, "psi=1e-05"), (None, "RW"), (float("nan"), "RW")],
)  # fmt: skip
def test_condition_label(psi: float | None, label: str) -> None:
    cond = Condition(kind="rw") if psi is None or math.isnan(psi) else Condition(kind="model", psi=psi)
    assert cond.label == label


@pytest.mark.parametrize(
    "bad",
    ["psi=abc", "fast", "psi=", "psi=nan", "psi=inf", "psi=1e999", "rw", " RW", "psi = 0.1", "psi=0.1x", "", "psi=0.1:c0=0.2", "Still"],
)
def test_a_stored_label_is_read_exactly(bad: str) -> None:
    with pytest.raises(ValueError, match="bad condition .*: expected .*'RW'.* or 'psi=<number>'$|numbers must be finite"):
        Condition.parse(bad, label=True)


def test_labels_read_as_their_kind_and_psi() -> None:
    assert Condition.parse("RW", label=True) == Condition(kind="rw")
    assert Condition.parse("still", label=True).robot.key == "still"
    assert Condition.parse("psi=0.005", label=True).psi == 0.005
    assert Condition.parse("psi=-1e-3", label=True).psi == -0.001


@given(st.floats(min_value=-1.0, max_value=1.0, exclude_min=True, exclude_max=True))
def test_condition_label_round_trips(psi: float) -> None:
    assert Condition.parse(Condition(kind="model", psi=psi).label, label=True).psi == psi


def test_conditions_sort_by_psi_then_rw() -> None:
    assert sort_conditions(["RW", "psi=0.01", "psi=0.001", "psi=0.005", "RW"]) == ["psi=0.001", "psi=0.005", "psi=0.01", "RW"]


def test_a_rows_events_are_each_once_in_the_order_of_a_tick_and_of_the_vocabulary() -> None:
    from experiments.data.records import sample_row
    from model.geometry import Pose
    from model.trial import TickRecord

    rec = TickRecord(3, 1, "pole:2", (1.0, 2.0), Pose(0.0, 0.0, 0.0), None, None, None, ("reached", "task_start"))

    def event(*extra: str) -> str:
        row = sample_row(rec, participant_id="P", trial=1, condition="RW", psi=None, phase="trial", wall_time=0.0, extra_events=extra)
        return row.event

    assert event("paused", "resumed", "resumed") == "task_start;resumed;reached;paused"
    with pytest.raises(ValueError, match="unknown event"):
        event("jumped")


def test_events_split_into_their_names() -> None:
    assert split_events("paused;focus_lost") == ("paused", "focus_lost")
    assert split_events("") == ()


def test_config_hash_is_canonical() -> None:
    a = {"field": {"w": 16.0, "h": 12.0}, "poles": [[-7, 0]], "psi": np.float64(0.01)}
    b = {"psi": 0.01, "poles": ((-7, 0),), "field": {"h": 12.0, "w": 16.0}}
    assert config_hash(a) == config_hash(b)
    assert len(config_hash(a)) == 64
    assert config_hash(a) != config_hash({**b, "psi": 0.005})
    with pytest.raises(ValueError):
        config_hash({"x": math.nan})
