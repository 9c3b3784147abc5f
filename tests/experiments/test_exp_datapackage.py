"""datapackage.json: every export folder is a Frictionless Data Package generated from
experiments/data/schema.py (the codebook's source), and `frictionless validate` holds the
data to it: types, constraints (ranges, allowed values, patterns) and missing values."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from experiments.data.codebook import DATAPACKAGE_FILE
from experiments.data.schema import CODEBOOK_FILE

HAI = str(Path(sys.executable).with_name("hai"))
FRICTIONLESS = str(Path(sys.executable).with_name("frictionless"))


def _validate(folder: Path) -> dict:
    r = subprocess.run(
        [FRICTIONLESS, "validate", "--json", str(folder / DATAPACKAGE_FILE)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "COLUMNS": "200"},
    )
    report = json.loads(r.stdout)
    assert (r.returncode == 0) == report["valid"], r.stderr
    return report


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "export"
    subprocess.run([HAI, "simulate", "experiment", "--out", str(out), "--conditions", "RW,psi=0.5", "--trials-per-condition", "1,1",
                    "--participants", "1", "--seed", "4"], check=True, capture_output=True, timeout=300)  # fmt: skip
    return out


def test_a_simulated_export_is_a_valid_data_package(simulated: Path) -> None:
    report = _validate(simulated)
    assert report["valid"], json.dumps(report["tasks"], indent=1)[:3000]
    resources = json.loads((simulated / DATAPACKAGE_FILE).read_text(encoding="utf-8"))["resources"]
    data_files = sorted(p.name for p in simulated.iterdir() if p.suffix == ".csv")
    assert sorted(r["path"] for r in resources) == data_files  # every CSV, the codebook too
    assert {t["name"] for t in report["tasks"]} == {r["name"] for r in resources}
    assert all(t["stats"]["rows"] > 0 for t in report["tasks"] if t["name"] in ("samples", "tasks", "trials"))


def test_the_package_says_what_the_codebook_says(simulated: Path) -> None:
    book = pd.read_csv(simulated / CODEBOOK_FILE, dtype=str, keep_default_na=False)
    package = json.loads((simulated / DATAPACKAGE_FILE).read_text(encoding="utf-8"))
    for res in package["resources"]:
        rows = book[book["file"] == res["path"]]
        fields = res["schema"]["fields"]
        assert [f["name"] for f in fields] == list(rows["variable"]), res["path"]
        assert [f["type"] for f in fields] == list(rows["type"]), res["path"]
        assert [f.get("unit", "") for f in fields] == list(rows["unit"]), res["path"]
        assert [int(f.get("constraints", {}).get("required", False)) for f in fields] == [int(v) for v in rows["required"]]
        assert res["schema"]["missingValues"] == [""]
    px = next(f for f in package["resources"][0]["schema"]["fields"] if f["name"] == "px")
    assert px == {
        "name": "px",
        "type": "number",
        "description": "Participant position x (world frame)",
        "unit": "m",
        "constraints": {"required": True},
    }


def _edit(folder: Path, file: str, row: int, column: str, value: str) -> None:
    path = folder / file
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    rows[row][rows[0].index(column)] = value
    with open(path, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh, lineterminator="\n").writerows(rows)


def test_frictionless_finds_data_that_breaks_the_schema(simulated: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(simulated, bad)
    _edit(bad, "samples.csv", 5, "phase", "warmup")  # not an allowed value
    _edit(bad, "samples.csv", 6, "px", "")  # a required cell left empty
    _edit(bad, "samples.csv", 7, "keys", "SW")  # not in WASD order
    _edit(bad, "trials.csv", 1, "missed_ticks", "-3")  # below the minimum
    _edit(bad, "tasks.csv", 1, "duration", "long")  # not a number
    report = _validate(bad)
    assert not report["valid"]
    found = {(t["name"], e["fieldName"], e["type"]) for t in report["tasks"] for e in t["errors"]}
    assert found == {
        ("samples", "phase", "constraint-error"),
        ("samples", "px", "constraint-error"),
        ("samples", "keys", "constraint-error"),
        ("trials", "missed_ticks", "constraint-error"),
        ("tasks", "duration", "type-error"),
    }
