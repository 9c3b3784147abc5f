"""`hai analyze` on bad input: exit code 2, one clear message, nothing in OUT."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from app.cli.analyze import register


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def root() -> None:
        """Stands in for the root `hai` app."""

    register(app)
    return app


def _edit(path: Path, fn: Callable[[pd.DataFrame], pd.DataFrame]) -> None:
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    fn(df).to_csv(path, index=False)


def _first_trial(d: pd.DataFrame) -> pd.Series:
    return (d["participant_id"] == "P001") & (d["trial"] == "1")


def _missing_file(e: Path) -> None:
    (e / "trials.csv").unlink()


def _missing_column(e: Path) -> None:
    _edit(e / "samples.csv", lambda d: d.drop(columns=["py"]))


def _no_trial_rows(e: Path) -> None:
    _edit(e / "samples.csv", lambda d: d[d["phase"] != "trial"])


def _bad_condition_psi_abc(e: Path) -> None:
    _edit(e / "samples.csv", lambda d: d.assign(condition=d["condition"].where(~_first_trial(d), "psi=abc")))


def _bad_condition_fast(e: Path) -> None:
    _edit(e / "trials.csv", lambda d: d.assign(condition=d["condition"].where(~_first_trial(d), "fast")))


def _trial_without_pole_tasks(e: Path) -> None:
    _edit(e / "samples.csv", lambda d: d[~(_first_trial(d) & d["target"].str.startswith("pole:") & (d["phase"] == "trial"))])


def _non_numeric(e: Path) -> None:
    _edit(e / "samples.csv", lambda d: d.assign(px=d["px"].where(d.index != 40, "abc")))


def _tasks_disagree(e: Path) -> None:
    def fn(d: pd.DataFrame) -> pd.DataFrame:
        i = d.index[(d["phase"] == "trial") & (d["target"] != "object")][5]
        d.loc[i, "a_void"] = repr(float(d.loc[i, "a_void"]) * 1.01)
        return d

    _edit(e / "tasks.csv", fn)


CASES = [
    (_missing_file, [], "missing file trials.csv"),
    (_missing_column, [], "samples.csv: missing column(s) 'py'"),
    (_no_trial_rows, [], "samples.csv has no rows with phase 'trial'"),
    (_bad_condition_psi_abc, [], "bad condition 'psi=abc': expected 'RW' or 'psi=<number>'"),
    (_bad_condition_fast, [], "trials.csv, column 'condition', row 1 (line 2): bad condition 'fast'"),
    (_trial_without_pole_tasks, [], "participant P001, trial 1 has no pole tasks"),
    (_non_numeric, [], "samples.csv, column 'px', row 41 (line 42): 'abc' is not a finite number"),
    (_tasks_disagree, [], "tasks.csv disagrees with samples.csv for participant P001, trial 1, phase trial, task"),
    (None, ["--iter", "500", "--warmup", "500"], "--warmup (500) must be smaller than --iter (500)"),
    (None, ["--chains", "0"], "--chains must be at least 1"),
]


@pytest.mark.parametrize(("breaker", "args", "message"), CASES, ids=[m[:40] for *_, m in CASES])
def test_bad_input_exits_2_with_one_message_and_writes_nothing(
    export_copy: Path, tmp_path: Path, breaker, args: list[str], message: str
) -> None:
    if breaker is not None:
        breaker(export_copy)
    out = tmp_path / "out"
    res = CliRunner().invoke(_app(), ["analyze", str(export_copy), "--out", str(out), "--no-progress", *args])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: ") and message in lines[0]
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["export"]  # no temp folder left behind


def test_an_existing_out_folder_is_left_as_it_was_on_error(export_copy: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").write_text("old")
    _missing_column(export_copy)
    res = CliRunner().invoke(_app(), ["analyze", str(export_copy), "--out", str(out), "--no-progress"])
    assert res.exit_code == 2
    assert [p.name for p in out.iterdir()] == ["results.json"] and (out / "results.json").read_text() == "old"


def test_help_describes_the_command() -> None:
    res = CliRunner().invoke(_app(), ["analyze", "--help"])
    assert res.exit_code == 0
    for opt in ("--out", "--chains", "--iter", "--warmup", "--seed", "--exclude-interrupted"):
        assert opt in res.output
    assert "warm-up" in res.output
