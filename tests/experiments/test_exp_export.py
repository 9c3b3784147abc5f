"""write_export / read_export: round trip, atomic writes, and validation messages."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments.data.export import read_export, write_export
from experiments.data.schema import (
    PARTICIPANT_COLUMNS,
    QUESTIONNAIRE_COLUMNS,
    QUESTIONNAIRE_EXTRA_COLUMNS,
    SAMPLE_COLUMNS,
    TASK_COLUMNS,
    TASK_EXTRA_COLUMNS,
    TRIAL_COLUMNS,
    ExportError,
    config_hash,
)
from experiments.data.tasks import build_tasks


def _frames() -> dict[str, pd.DataFrame]:
    n = 6
    samples = pd.DataFrame(
        {
            "participant_id": ["P01"] * n, "trial": [1] * n, "condition": ["psi=0.005"] * n, "psi": [0.005] * n,
            "phase": ["trial"] * n, "task": [1, 1, 1, 2, 2, 2],
            "target": ["pole:3"] * 3 + ["object"] * 3,
            "target_x": [7.0] * 3 + [0.3, 0.31, 0.32], "target_y": [-3.5] * 3 + [0.0, 0.01, 0.02],
            "tick": np.arange(n), "t": np.arange(n) * 0.05, "wall_time": 1.7e9 + np.arange(n) * 0.05 + 1 / 3,
            "px": [1 / 3, 0.4, 0.47, 0.5, 0.45, 0.4], "py": [0.1, 0.0, -0.1, -0.2, -0.1, 0.0],
            "p_yaw": [0.1] * n, "p_face_yaw": [0.2] * n,
            "rx": [0.0] * n, "ry": [0.0] * n, "r_yaw": [np.pi] * n,
            "r_c": [0.5] * n, "r_a": [0.5] * n, "est_c": [np.nan, 0.1, 0.2, 0.3, 0.4, 0.5], "est_a": [np.nan] * n,
            "keys": ["W", "WD", "", "S", "", "A"], "event": ["task_start", "", "reached", "task_start", "focus_lost", "reached"],
            "extra_col": ["x"] * n,
        }
    )  # fmt: skip
    trials = pd.DataFrame(
        [["P01", 1, "psi=0.005", 0.005, 0.5, 0.5, 12345678901, "done", "2025-01-01T10:00:00Z", "", 2, 0, 1, 3]], columns=list(TRIAL_COLUMNS)
    )
    participants = pd.DataFrame(
        [["P01", "prolific-abc", np.nan, "", 'a "quoted", note', "2025-01-01T09:00:00Z"]], columns=list(PARTICIPANT_COLUMNS)
    )
    questionnaire = pd.DataFrame(
        [["P01", 1, "psi=0.005", "safety", "6"], ["P01", 1, "psi=0.005", "free_text", "fine, thanks"]], columns=list(QUESTIONNAIRE_COLUMNS)
    )
    return {"samples": samples, "trials": trials, "participants": participants, "questionnaire": questionnaire}


def _meta() -> dict:
    return {"config": {"field": {"width": 16.0}, "poles": {"0": [-7.0, -3.5]}}}


def test_round_trip_gives_the_same_frames(tmp_path: Path) -> None:
    f = _frames()
    out = write_export(tmp_path / "exp", meta=_meta(), **f)
    e = read_export(out)
    pd.testing.assert_frame_equal(e.samples, f["samples"])
    pd.testing.assert_frame_equal(e.trials, f["trials"])
    pd.testing.assert_frame_equal(e.participants, f["participants"])
    pd.testing.assert_frame_equal(e.questionnaire[list(QUESTIONNAIRE_COLUMNS)], f["questionnaire"])
    # The writer scores what it knows: "safety" is an item of the default instrument, "free_text" of none.
    assert list(e.questionnaire["instrument"]) == ["paper", ""] and list(e.questionnaire["row_type"]) == ["item", "item"]
    assert e.questionnaire["score"].iloc[0] == 6.0 and np.isnan(e.questionnaire["score"].iloc[1])
    pd.testing.assert_frame_equal(e.tasks, build_tasks(f["samples"]))
    assert e.samples["px"].iloc[0] == 1 / 3  # written with round-trip precision
    assert e.meta.config == _meta()["config"]
    assert e.meta.config_hash == config_hash(_meta()["config"])
    assert e.meta.software_version and e.meta.export_time


def test_columns_are_written_in_spec_order_with_extras_after(tmp_path: Path) -> None:
    f = _frames()
    f["samples"] = f["samples"][list(reversed(f["samples"].columns))]
    out = write_export(tmp_path / "exp", meta=_meta(), **f)
    header = (out / "samples.csv").read_text().splitlines()[0].split(",")
    assert header == [*SAMPLE_COLUMNS, "extra_col"]
    assert (out / "tasks.csv").read_text().splitlines()[0].split(",") == [*TASK_COLUMNS, *TASK_EXTRA_COLUMNS]
    assert (out / "samples.csv").read_text().splitlines()[1].split(",")[-4:] == ["", "W", "task_start", "x"]


def test_questionnaire_defaults_to_a_header_only_file(tmp_path: Path) -> None:
    f = _frames()
    del f["questionnaire"]
    out = write_export(tmp_path / "exp", meta=_meta(), **f)
    assert (out / "questionnaire.csv").read_text() == ",".join([*QUESTIONNAIRE_COLUMNS, *QUESTIONNAIRE_EXTRA_COLUMNS]) + "\n"
    assert read_export(out).questionnaire.empty


def test_a_failed_write_leaves_nothing(tmp_path: Path) -> None:
    f = _frames()
    f["trials"] = f["trials"].drop(columns=["seed"])
    with pytest.raises(ValueError, match="trials.csv: frame lacks column"):
        write_export(tmp_path / "exp", meta=_meta(), **f)
    assert list(tmp_path.iterdir()) == []


def test_an_existing_export_is_replaced_only_when_asked(tmp_path: Path) -> None:
    f = _frames()
    out = write_export(tmp_path / "exp", meta=_meta(), **f)
    with pytest.raises(FileExistsError):
        write_export(out, meta=_meta(), **f)
    f["samples"].loc[0, "px"] = 0.25
    write_export(out, meta=_meta(), overwrite=True, **f)
    assert read_export(out).samples["px"].iloc[0] == 0.25
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp"]


def test_meta_hash_must_match_its_config(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="config_hash"):
        write_export(tmp_path / "exp", meta={**_meta(), "config_hash": "0" * 64}, **_frames())
    out = write_export(tmp_path / "exp", meta=_meta(), **_frames())
    meta = json.loads((out / "meta.json").read_text())
    meta["config"]["field"]["width"] = 20.0
    (out / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ExportError, match="config_hash does not match"):
        read_export(out)


def _rewrite(path: Path, edit) -> None:
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    edit(df)
    df.to_csv(path, index=False)


def _set(col: str, value: str, row: int | None = None, **more: str):
    """An edit: set ``col`` to ``value`` in one data row (0-based) or all, plus ``more`` columns."""

    def edit(d: pd.DataFrame) -> None:
        for c, v in {col: value, **more}.items():
            if row is None:
                d[c] = v
            else:
                d.loc[row, c] = v

    return edit


def _drop(*cols: str):
    def edit(d: pd.DataFrame) -> None:
        for c in cols:
            del d[c]

    return edit


@pytest.mark.parametrize(
    ("file", "edit", "message"),
    [
        ("samples.csv", _set("px", "1,5", 3), r"samples.csv, column 'px', row 4 \(line 5\): '1,5' is not a finite number"),
        ("samples.csv", _set("tick", "2.5", 2), r"samples.csv, column 'tick', row 3 \(line 4\): '2.5' is not an integer"),
        ("samples.csv", _set("py", "", 1), r"samples.csv, column 'py', row 2 \(line 3\): empty value in a required column"),
        ("samples.csv", _set("condition", "fast"), r"samples.csv, column 'condition', row 1 \(line 2\): bad condition 'fast'"),
        ("samples.csv", _set("event", "teleported", 4), r"samples.csv, column 'event', row 5 \(line 6\): 'teleported' is not"),
        ("samples.csv", _set("keys", "DW", 4), r"samples.csv, column 'keys', row 5 \(line 6\): 'DW' is not movement keys"),
        ("samples.csv", _set("psi", "0.01"), r"samples.csv, column 'psi', row 1 \(line 2\): psi is 0.01 but condition 'psi=0.005' means psi 0.005"),
        ("samples.csv", _set("condition", "", 0, psi=""), r"samples.csv, column 'condition', row 1 \(line 2\): empty condition on a row of phase 'trial'"),
        ("samples.csv", _set("trial", "0", 0), r"samples.csv, column 'trial', row 1 \(line 2\): trial 0 on a row of phase 'trial'"),
        ("samples.csv", _set("tick", "1", 2), r"samples.csv, row 3 \(line 4\): tick 1 appears twice in participant P01, trial 1"),
        ("trials.csv", _set("condition", "psi=abc"), r"trials.csv, column 'condition', row 1 \(line 2\): bad condition 'psi=abc'"),
        ("trials.csv", _set("status", "finished"), r"trials.csv, column 'status', row 1 \(line 2\): 'finished' is not a status"),
        ("trials.csv", _drop("n_pauses", "seed"), r"trials.csv: missing column\(s\) 'seed', 'n_pauses'"),
        ("trials.csv", _set("condition", "RW", psi=""), r"participant P01, trial 1 is 'psi=0.005' in samples.csv but 'RW' in trials.csv"),
        ("participants.csv", _set("age", "twenty"), r"participants.csv, column 'age', row 1 \(line 2\): 'twenty' is not a finite number"),
    ],
)  # fmt: skip
def test_read_export_names_the_problem(tmp_path: Path, file: str, edit, message: str) -> None:
    out = write_export(tmp_path / "exp", meta=_meta(), **_frames())
    _rewrite(out / file, edit)
    with pytest.raises(ExportError, match=message):
        read_export(out)


def test_read_export_reports_a_missing_file_and_an_empty_file(tmp_path: Path) -> None:
    out = write_export(tmp_path / "exp", meta=_meta(), **_frames())
    (out / "participants.csv").write_text("")
    with pytest.raises(ExportError, match="participants.csv: the file is empty"):
        read_export(out)
    (out / "participants.csv").unlink()
    with pytest.raises(ExportError, match="missing file participants.csv"):
        read_export(out)
    with pytest.raises(ExportError, match="no such export folder"):
        read_export(tmp_path / "nope")


def test_pilot_participants_are_left_out_unless_asked_for(export_copy: Path) -> None:

    from experiments.analysis.analyze import without_pilots
    from experiments.data.schema import InputError

    parts = pd.read_csv(export_copy / "participants.csv", dtype=str, keep_default_na=False)
    pilot = parts["participant_id"].iloc[0]
    parts["pilot"] = ["1"] + ["0"] * (len(parts) - 1)
    parts.to_csv(export_copy / "participants.csv", index=False)
    exp = read_export(export_copy)
    kept, left_out = without_pilots(exp)
    assert left_out == [pilot]
    for df in (kept.samples, kept.tasks, kept.trials, kept.participants, kept.questionnaire):
        assert pilot not in set(df["participant_id"].astype(str))
    assert len(kept.trials) == (exp.trials["participant_id"] != pilot).sum() > 0
    parts["pilot"] = "1"
    parts.to_csv(export_copy / "participants.csv", index=False)
    with pytest.raises(InputError, match="include-pilot"):
        without_pilots(read_export(export_copy))
