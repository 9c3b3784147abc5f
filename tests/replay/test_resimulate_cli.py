"""`hai resimulate` on a simulated export: every trial matches (exit 0); one robot value
changed by 1e-6 is a mismatch (exit 1); bad input is exit 2; the JSON last line."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.cli.main import app
from experiments.simulation.simulate import simulate_experiment

runner = CliRunner()


@pytest.fixture(scope="module")
def sim_export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # One trial per paper condition: model robots and the random walker.
    return simulate_experiment(
        tmp_path_factory.mktemp("sim") / "export", trials_per_condition=[1, 1, 1, 1], participants=4, seed=5, progress=False, workers=1
    )


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_a_simulated_export_resimulates_exactly(sim_export: Path) -> None:
    r = runner.invoke(app, ["resimulate", str(sim_export), "--json"])
    assert r.exit_code == 0, r.output
    assert _last_json(r.output) == {"trials": 4, "mismatched": 0, "max_abs_dev": 0.0}
    assert "RW" in r.output and "largest deviation per column" in r.output


@pytest.mark.parametrize("column", ["rx", "est_a"])
def test_one_robot_value_changed_by_1e6_is_a_mismatch(sim_export: Path, tmp_path: Path, column: str) -> None:
    bad = tmp_path / "export"
    shutil.copytree(sim_export, bad)
    path = bad / "samples.csv"
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    col = rows[0].index(column)
    k = next(i for i, r in enumerate(rows[1:], start=1) if r[rows[0].index("phase")] == "trial" and r[col] and i > 500)
    rows[k][col] = repr(float(rows[k][col]) + 1e-6)
    with path.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    r = runner.invoke(app, ["resimulate", str(bad), "--json"])
    assert r.exit_code == 1, r.output
    last = _last_json(r.output)
    assert last["mismatched"] == 1 and last["trials"] == 4
    assert last["max_abs_dev"] == pytest.approx(1e-6, rel=1e-6)
    assert "MISMATCH" in r.output and column in r.output


def test_bad_input_exits_2(tmp_path: Path) -> None:
    r = runner.invoke(app, ["resimulate", str(tmp_path / "nowhere")])
    assert r.exit_code == 2 and "no such folder" in r.output
    (tmp_path / "empty").mkdir()
    r = runner.invoke(app, ["resimulate", str(tmp_path / "empty")])
    assert r.exit_code == 2 and "neither an export folder" in r.output
