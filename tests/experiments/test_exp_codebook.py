"""codebook.csv and the Psych-DS dataset_description.json of every export folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from experiments.data.export import BIDS_SOURCE_DIR, write_export
from experiments.data.schema import CODEBOOK_FILE, FILES

DATA_SUFFIXES = (".csv", ".parquet")


def _header(path: Path) -> list[str]:
    if path.suffix == ".parquet":
        return list(pq.read_schema(path).names)
    return path.read_text(encoding="utf-8").splitlines()[0].split(",")


def check_codebook(folder: Path) -> pd.DataFrame:
    """codebook.csv lists exactly the columns of the tabular files in ``folder``, in order."""
    book = pd.read_csv(folder / CODEBOOK_FILE, dtype=str, keep_default_na=False)
    assert {"file", "variable", "description", "type", "unit"} <= set(book.columns)
    data_files = sorted(p.name for p in folder.iterdir() if p.suffix in DATA_SUFFIXES)
    assert sorted(book["file"].unique()) == data_files  # every file, and no file that is not there
    for name in data_files:
        assert list(book.loc[book["file"] == name, "variable"]) == _header(folder / name), name
    assert (book["description"] != "").all() and set(book["type"]) <= {"string", "integer", "number"}
    return book


def test_the_synthetic_export_describes_every_column(small_export: Path) -> None:
    book = check_codebook(small_export)
    px = book[(book["file"] == "samples.csv") & (book["variable"] == "px")].iloc[0]
    assert px["unit"] == "m" and px["type"] == "number" and px["required"] == "1"
    share = book[(book["file"] == "tasks.csv") & (book["variable"] == "share_personal")].iloc[0]
    assert share["allowed"] == "0 to 1" and "1.2 m" in share["description"]


def test_parquet_and_bids_exports_describe_their_files(frames: dict, tmp_path: Path) -> None:
    pq_out = write_export(tmp_path / "pq", format="parquet", **frames)
    book = check_codebook(pq_out)
    assert "samples.parquet" in set(book["file"]) and "samples.csv" not in set(book["file"])
    bids_out = write_export(tmp_path / "bids", format="bids-motion", **frames)
    check_codebook(bids_out / BIDS_SOURCE_DIR)


def test_an_undeclared_extra_column_is_listed_as_such(frames: dict, tmp_path: Path) -> None:
    frames["samples"] = frames["samples"].assign(lab_note="x", lab_counter=7)
    out = write_export(tmp_path / "exp", **frames)
    book = check_codebook(out)
    extra = book[book["variable"].isin(["lab_note", "lab_counter"])]
    assert list(extra["type"]) == ["string", "integer"]
    assert extra["description"].str.contains("Not declared").all()


def test_the_check_fails_on_a_file_the_codebook_does_not_describe(small_export: Path, tmp_path: Path) -> None:
    folder = tmp_path / "e"
    shutil.copytree(small_export, folder)
    (folder / "notes.csv").write_text("a,b\n1,2\n")
    with pytest.raises(AssertionError):
        check_codebook(folder)
    (folder / "notes.csv").unlink()
    tasks = pd.read_csv(folder / "tasks.csv", dtype=str, keep_default_na=False).drop(columns=["min_ttc"])
    tasks.to_csv(folder / "tasks.csv", index=False)
    with pytest.raises(AssertionError):
        check_codebook(folder)


def test_every_declared_column_has_a_description_and_a_type() -> None:
    for name, cols in FILES.items():
        assert len({c.name for c in cols}) == len(cols), name
        for c in cols:
            assert c.description and c.type in ("string", "integer", "number"), (name, c.name)
            if c.minimum is not None and c.maximum is not None:
                assert c.minimum < c.maximum


def test_dataset_description_is_a_psych_ds_schema_org_dataset(small_export: Path) -> None:
    d = json.loads((small_export / "dataset_description.json").read_text(encoding="utf-8"))
    assert d["@context"] == "https://schema.org/" and d["@type"] == "Dataset"
    assert d["name"] and d["description"] and d["schemaVersion"].startswith("Psych-DS")
    names = [v["name"] for v in d["variableMeasured"]]
    book = pd.read_csv(small_export / CODEBOOK_FILE, dtype=str, keep_default_na=False)
    data_vars = book.loc[book["file"] != CODEBOOK_FILE, "variable"]
    assert names == list(dict.fromkeys(data_vars))  # each column name of the data files, once
    pv = {v["name"]: v for v in d["variableMeasured"]}
    assert all(v["@type"] == "PropertyValue" and v["description"] for v in pv.values())
    assert pv["px"]["unitText"] == "m" and pv["a_void"]["minValue"] == 0 and pv["a_void"]["maxValue"] == 1
    assert "samples.csv" in pv["participant_id"]["description"] and "tasks.csv" in pv["participant_id"]["description"]
