"""trials.csv tells reached, skipped and interrupted tasks apart (issue 15)."""

from __future__ import annotations

import pandas as pd

from app.schemas import Condition
from app.store.export import _trials
from experiments.data.schema import FILES, TRIAL_COLUMNS, TRIAL_EXTRA_COLUMNS


def test_a_trial_with_two_reached_and_eight_skipped_is_not_ten_done() -> None:
    events = ["task_start", "reached", "resumed", "resumed", "reached"] + ["skipped"] * 8
    tasks = [1, 1, 2, 3, 3] + list(range(3, 11))
    ticks = [100 * i for i in range(len(events))]  # the two resumes far apart: two interruptions
    s = pd.DataFrame({"participant_id": "P1", "phase": "trial", "trial": 1, "tick": ticks, "task": tasks, "event": events})
    ph = pd.DataFrame([{"participant_id": "P1", "trial": 1, "condition": Condition(kind="model", psi=0.01).model_dump_json(),
                        "seed": 3, "status": "done", "started_at": 1.0, "ended_at": 2.0}])  # fmt: skip
    no_telemetry = pd.DataFrame(columns=["participant_id", "trial", "phase", "measures"])
    trials = _trials(ph, s, no_telemetry)
    row = trials.iloc[0]
    assert list(trials.columns) == [*TRIAL_COLUMNS, *TRIAL_EXTRA_COLUMNS]
    assert (row["n_reached"], row["n_skipped"], row["n_tasks_done"]) == (2, 8, 10)
    assert row["n_interrupted"] == 2  # tasks 2 and 3 were resumed; task 3 twice counts once
    assert row["n_pauses"] == 2


def test_the_new_columns_are_in_the_codebook_catalogue() -> None:
    names = {c.name for c in FILES["trials.csv"]}
    assert {"n_reached", "n_skipped", "n_interrupted"} <= names


def test_rapid_reconnect_pauses_are_one_interruption_and_every_row_stays() -> None:
    # Ten resumes 5 ticks apart (a page reconnecting and restarting every 0.25 s), then one
    # 25 ticks later (more than a second of running after the last): two interruptions.
    resumed_at = [40 + 5 * i for i in range(10)] + [40 + 5 * 9 + 25]
    events = ["resumed" if t in resumed_at else ("paused" if t + 1 in resumed_at else "") for t in range(200)]
    s = pd.DataFrame({"participant_id": "P1", "phase": "trial", "trial": 1, "tick": range(200), "task": 1, "event": events})
    ph = pd.DataFrame([{"participant_id": "P1", "trial": 1, "condition": Condition(kind="model", psi=0.01).model_dump_json(),
                        "seed": 3, "status": "running", "started_at": 1.0, "ended_at": None}])  # fmt: skip
    no_telemetry = pd.DataFrame(columns=["participant_id", "trial", "phase", "measures"])
    row = _trials(ph, s, no_telemetry).iloc[0]
    assert row["n_pauses"] == 2
    assert row["n_interrupted"] == 1
    # 19 ticks of running is still the same interruption; 20 is a new one.
    for gap, expected in ((19, 1), (20, 2)):
        events = ["resumed" if t in (50, 50 + gap) else "" for t in range(120)]
        s = pd.DataFrame({"participant_id": "P1", "phase": "trial", "trial": 1, "tick": range(120), "task": 1, "event": events})
        assert _trials(ph, s, no_telemetry).iloc[0]["n_pauses"] == expected, gap
