"""Writing and reading an export folder (docs/DATA.md): the one reader and writer of the format.

``write_export`` writes into a hidden sibling folder and renames it into place, so a
failure never leaves a half export. ``read_export`` validates (``experiments.data.validation``)
and raises ``ExportError`` with one message that names the file, column and row of the
first problem. Row numbers count data rows from 1 (row 1 is line 2 of the file).
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from pydantic import ValidationError

from experiments.data import validation
from experiments.data.codebook import DATAPACKAGE_FILE, codebook, datapackage, dataset_description
from experiments.data.instruments import Instrument, score_questionnaire
from experiments.data.schema import (
    CODEBOOK_FILE,
    DATASET_DESCRIPTION_FILE,
    FILE_COLUMNS,
    FILES,
    INT_COLUMNS,
    META_FILE,
    QUESTIONNAIRE_COLUMNS,
    ExportError,
    Meta,
    _json_default,
    config_hash,
    iso_time,
)
from experiments.data.tasks import build_tasks

CSV_FILES = ("samples.csv", "tasks.csv", "trials.csv", "questionnaire.csv", "participants.csv")


@dataclass(frozen=True)
class Export:
    """A read and validated export folder."""

    path: Path
    samples: pd.DataFrame
    tasks: pd.DataFrame
    trials: pd.DataFrame
    participants: pd.DataFrame
    questionnaire: pd.DataFrame
    meta: Meta


def software_version() -> str:
    try:
        return metadata.version("hai-consideration")
    except metadata.PackageNotFoundError:
        return "unknown"


# --- writing ---------------------------------------------------------------------------


def _ordered(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """core columns, then the catalogue's other columns, then any undeclared ones."""
    spec = list(FILE_COLUMNS[name]) + [c.name for c in FILES[name] if not c.spec and c.name in df.columns]
    missing = [c for c in FILE_COLUMNS[name] if c not in df.columns]
    if missing:
        raise ValueError(f"{name}: frame lacks column(s) {', '.join(missing)}")
    df = df[spec + [c for c in df.columns if c not in spec]].copy()
    for col in INT_COLUMNS[name]:
        if col in df.columns:
            v = df[col]
            if v.dtype == bool:
                df[col] = v.astype(np.int64)
            elif v.dtype.kind == "f" and v.notna().all() and (v % 1 == 0).all():
                df[col] = v.astype(np.int64)  # so that 3.0 is written as 3
    return df


def _write_csv(df: pd.DataFrame, path: Path) -> None:
    # float_format=None writes Python's shortest round-trip repr: reading gives the same float.
    df.to_csv(path, index=False, na_rep="", lineterminator="\n", encoding="utf-8")


def _complete_meta(meta: Mapping[str, Any]) -> dict[str, Any]:
    if "config" not in meta:
        raise ValueError("meta must contain 'config' (the whole configuration)")
    out = dict(meta)
    out.setdefault("software_version", software_version())
    out.setdefault("export_time", iso_time(time.time(), "seconds"))
    h = config_hash(out["config"])
    if out.setdefault("config_hash", h) != h:
        raise ValueError("meta['config_hash'] is not the hash of meta['config']; leave it out to have it computed")
    # Round-trip through JSON so numpy values in the config become plain JSON now.
    plain: dict[str, Any] = json.loads(json.dumps(out, default=_json_default, allow_nan=False))
    Meta.model_validate(plain)
    return plain


FORMATS = ("csv", "parquet", "bids-motion")
SAMPLES_PARQUET = "samples.parquet"
#: Where a bids-motion export keeps the complete tabular export (BIDS leaves sourcedata/ alone).
BIDS_SOURCE_DIR = Path("sourcedata") / "hai"


def write_export(
    out_dir: str | os.PathLike[str],
    *,
    samples: pd.DataFrame,
    trials: pd.DataFrame,
    participants: pd.DataFrame,
    meta: Mapping[str, Any],
    questionnaire: pd.DataFrame | None = None,
    tasks: pd.DataFrame | None = None,
    overwrite: bool = False,
    format: str = "csv",
    instruments: Iterable[Instrument] | None = None,
) -> Path:
    """Write an export folder atomically and return its path.

    ``tasks`` defaults to ``build_tasks(samples)``; ``questionnaire`` None or empty writes a
    header-only file; its answers are scored with ``instruments`` (default: the bundled
    ones, matched by item id). ``meta`` must contain ``config``; ``software_version``,
    ``export_time`` and ``config_hash`` are filled in when absent. An existing non-empty
    ``out_dir`` is replaced only with ``overwrite=True``.

    ``format``: ``csv`` (docs/DATA.md), ``parquet`` (samples as samples.parquet, the rest as
    CSV) or ``bids-motion`` (a BIDS dataset of the trials, with the csv export kept in
    sourcedata/hai/). Every csv or parquet folder also gets codebook.csv, a Psych-DS
    dataset_description.json and a Frictionless datapackage.json.
    """
    if format not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {format!r}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} is not empty (pass overwrite=True to replace it)")
    meta_full = _complete_meta(meta)
    if tasks is None:
        tasks = build_tasks(samples)
    scored = score_questionnaire(
        questionnaire if questionnaire is not None else pd.DataFrame(columns=list(QUESTIONNAIRE_COLUMNS)), instruments
    )
    frames = {
        "samples.csv": samples,
        "tasks.csv": tasks,
        "trials.csv": trials,
        "questionnaire.csv": scored,
        "participants.csv": participants,
    }
    ordered = {name: _ordered(df, name) for name, df in frames.items()}

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        if format == "bids-motion":
            from experiments.data.bids import write_bids

            _write_tabular(tmp / BIDS_SOURCE_DIR, ordered, meta_full, parquet=False)
            write_bids(
                tmp, samples=ordered["samples.csv"], trials=ordered["trials.csv"], participants=ordered["participants.csv"], meta=meta_full
            )
        else:
            _write_tabular(tmp, ordered, meta_full, parquet=format == "parquet")
        _replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_tabular(folder: Path, ordered: Mapping[str, pd.DataFrame], meta: Mapping[str, Any], *, parquet: bool) -> None:
    """The data files, codebook.csv, dataset_description.json, datapackage.json and meta.json into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    written: dict[str, pd.DataFrame] = {}
    for name, df in ordered.items():
        if parquet and name == "samples.csv":
            df.to_parquet(folder / SAMPLES_PARQUET, engine="pyarrow", index=False)
            written[SAMPLES_PARQUET] = df
        else:
            _write_csv(df, folder / name)
            written[name] = df
    _write_csv(codebook(written), folder / CODEBOOK_FILE)
    description = dataset_description(written, meta)
    (folder / DATASET_DESCRIPTION_FILE).write_text(json.dumps(description, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    package = datapackage(written, meta)
    (folder / DATAPACKAGE_FILE).write_text(json.dumps(package, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    (folder / META_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n", encoding="utf-8")


def _replace_dir(src: Path, dst: Path) -> None:
    """Move the finished folder ``src`` to ``dst``; an old ``dst`` is removed only afterwards."""
    if not dst.exists():
        os.rename(src, dst)
        return
    old = dst.parent / f".{dst.name}.old-{uuid.uuid4().hex[:8]}"
    os.rename(dst, old)
    try:
        os.rename(src, dst)
    except BaseException:
        os.rename(old, dst)
        raise
    shutil.rmtree(old, ignore_errors=True)


# --- reading ---------------------------------------------------------------------------


def _samples_file(root: Path) -> Path:
    csv, parquet = root / "samples.csv", root / SAMPLES_PARQUET
    if csv.is_file() and parquet.is_file():
        raise ExportError(f"{root}: has both samples.csv and {SAMPLES_PARQUET}; keep one")
    if not (csv.is_file() or parquet.is_file()):
        raise ExportError(f"{root}: missing file samples.csv (or {SAMPLES_PARQUET})")
    return csv if csv.is_file() else parquet


def read_export(path: str | os.PathLike[str], *, require_trials: bool = True) -> Export:
    """Read and validate an export folder; raise ExportError naming the first problem.

    Samples come from samples.csv or samples.parquet (``--format parquet``); a
    bids-motion export is read from the csv export it keeps in sourcedata/hai/. With
    ``require_trials`` (the analysis's case) an export must contain trial rows, and every
    trial marked done must contain at least one pole task.
    """
    root = Path(path)
    if not root.is_dir():
        raise ExportError(f"{root}: no such export folder")
    if not (root / META_FILE).is_file() and (root / BIDS_SOURCE_DIR / META_FILE).is_file():
        root = root / BIDS_SOURCE_DIR
    samples_path = _samples_file(root)
    for name in (*CSV_FILES[1:], META_FILE):
        if not (root / name).is_file():
            raise ExportError(f"{root}: missing file {name}")
    try:
        meta = Meta.model_validate(json.loads((root / META_FILE).read_text(encoding="utf-8")))
    except json.JSONDecodeError as e:
        raise ExportError(f"{root / META_FILE}: not valid JSON ({e})") from None
    except ValidationError as e:
        err = e.errors()[0]
        raise ExportError(f"{root / META_FILE}: {'.'.join(map(str, err['loc'])) or 'top level'}: {err['msg']}") from None
    if not meta.hash_matches():
        raise ExportError(f"{root / META_FILE}: config_hash does not match the config (the file was edited or corrupted)")
    frames: dict[str, pd.DataFrame] = {}
    for name in CSV_FILES:
        if name == "samples.csv" and samples_path.suffix == ".parquet":
            df = validation.read_parquet_file(samples_path, name)
        else:
            df = validation.coerce(validation.read_csv_file(root / name), name)
        validation.validate_file(df, name)
        frames[name] = df
    validation.check_consistency(frames["samples.csv"], frames["trials.csv"], require_trials)
    return Export(
        path=root,
        samples=frames["samples.csv"],
        tasks=frames["tasks.csv"],
        trials=frames["trials.csv"],
        participants=frames["participants.csv"],
        questionnaire=frames["questionnaire.csv"],
        meta=meta,
    )
