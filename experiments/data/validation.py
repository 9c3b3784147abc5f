"""Checking the files of an export folder (docs/DATA.md) while reading them: the reader's half.

Every check raises ``ExportError`` with one message that names the file, column and row
of the first problem; rows count data rows from 1 (row 1 is line 2 of the file).
``experiments.data.export.read_export`` calls these in order: read (CSV or Parquet), coerce the
declared columns to their types, check each file's values, then the files against each other.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.data.schema import (
    EVENTS,
    FILE_COLUMNS,
    FLOAT_COLUMNS,
    INT_COLUMNS,
    KEY_ORDER,
    PHASES,
    REQUIRED_FLOAT_COLUMNS,
    REQUIRED_STRING_COLUMNS,
    TRIAL_STATUSES,
    ExportError,
    is_pole_target,
)
from model.condition import Condition
from model.tasks import parse_target


def _row(i: int) -> str:
    return f"row {i + 1} (line {i + 2})"


def read_csv_file(path: Path) -> pd.DataFrame:
    name = path.name
    try:
        return pd.read_csv(path, dtype=str, keep_default_na=False, na_filter=False, encoding="utf-8")
    except pd.errors.EmptyDataError:
        raise ExportError(f"{path}: the file is empty (not even a header line)") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as e:
        raise ExportError(f"{path}: not a readable CSV file ({str(e).strip()})") from None
    except OSError as e:
        raise ExportError(f"{path}: cannot read {name} ({e.strerror})") from None


def coerce(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """Check and convert the declared columns of one file; extra columns stay strings."""
    missing = [c for c in FILE_COLUMNS[name] if c not in df.columns]
    if missing:
        raise ExportError(f"{name}: missing column(s) {', '.join(repr(c) for c in missing)}")
    df = df.copy()
    for col in REQUIRED_STRING_COLUMNS[name]:
        empty = np.flatnonzero((df[col].str.strip() == "").to_numpy())
        if empty.size:
            raise ExportError(f"{name}, column {col!r}, {_row(empty[0])}: empty value in a required column")
    for col in INT_COLUMNS[name] + FLOAT_COLUMNS[name]:
        if col not in df.columns:  # only optional extras (tasks.csv 'reached') can be absent
            continue
        is_int = col in INT_COLUMNS[name]
        raw = df[col].str.strip()
        empty = (raw == "").to_numpy()
        vals = pd.to_numeric(raw.where(~empty), errors="coerce")
        arr = vals.to_numpy(dtype=float)
        bad = np.flatnonzero(~empty & ~np.isfinite(arr))
        if bad.size:
            i = bad[0]
            raise ExportError(f"{name}, column {col!r}, {_row(i)}: {df[col].iloc[i]!r} is not a finite number")
        if (is_int or col in REQUIRED_FLOAT_COLUMNS[name]) and empty.any():
            raise ExportError(f"{name}, column {col!r}, {_row(int(np.flatnonzero(empty)[0]))}: empty value in a required column")
        if is_int:
            frac = np.flatnonzero(arr % 1 != 0)
            if frac.size:
                i = frac[0]
                raise ExportError(f"{name}, column {col!r}, {_row(i)}: {df[col].iloc[i]!r} is not an integer")
            df[col] = vals if vals.dtype.kind in "iu" else vals.astype(np.int64)
        else:
            df[col] = vals.astype(np.float64)
    return df


def _check_unique_values(df: pd.DataFrame, name: str, col: str, ok: Callable[[Any], bool], what: str | Callable[[Any], str]) -> None:
    """Raise at the first row whose value fails ``ok``; each distinct value is tested once
    (samples.csv has ~10^5 rows but few distinct phases, targets, events)."""
    codes, uniques = pd.factorize(df[col])
    for j, v in enumerate(uniques):
        if not ok(v):
            i = int(np.flatnonzero(codes == j)[0])
            msg = what(v) if callable(what) else f"{v!r} is not {what}"
            raise ExportError(f"{name}, column {col!r}, {_row(i)}: {msg}")


def _condition_ok(allow_empty: bool) -> Callable[[str], bool]:
    def ok(v: str) -> bool:
        if v == "":
            return allow_empty
        try:
            Condition.parse(v, label=True)
        except ValueError:
            return False
        return True

    return ok


def _condition_msg(v: str) -> str:
    if v == "":
        return "empty condition (expected 'RW' or 'psi=<number>')"
    return f"bad condition {v!r}: expected 'RW' or 'psi=<number>' (e.g. 'psi=0.001')"


def _target_ok(v: str) -> bool:
    try:
        parse_target(v)
    except ValueError:
        return False
    return True


def _events_ok(v: str) -> bool:
    return all(e in EVENTS for e in v.split(";")) if v else True


def _keys_ok(v: str) -> bool:
    return "".join(k for k in KEY_ORDER if k in v) == v


def _check_psi(df: pd.DataFrame, name: str) -> None:
    """psi must agree with condition wherever a condition is given."""
    given = (df["condition"] != "").to_numpy()
    want = df["condition"].map({c: (np.nan if c == "" else Condition.parse(c, label=True).psi) for c in df["condition"].unique()})
    want_v = want.to_numpy(dtype=float)
    psi = df["psi"].to_numpy(dtype=float)
    agree = (np.isnan(want_v) & np.isnan(psi)) | np.isclose(psi, want_v, rtol=1e-12, atol=0.0)
    bad = np.flatnonzero(given & ~agree)
    if bad.size:
        i = int(bad[0])
        meant = "empty" if np.isnan(want_v[i]) else repr(float(want_v[i]))
        has = "empty" if np.isnan(psi[i]) else repr(float(psi[i]))
        raise ExportError(f"{name}, column 'psi', {_row(i)}: psi is {has} but condition {df['condition'].iloc[i]!r} means psi {meant}")


def validate_file(df: pd.DataFrame, name: str) -> None:
    if "phase" in df.columns:
        _check_unique_values(df, name, "phase", lambda v: v in PHASES, f"a phase ({', '.join(PHASES)})")
    if "target" in df.columns:
        _check_unique_values(df, name, "target", _target_ok, "a target ('pole:<K>' or 'object')")
    if name in ("samples.csv", "tasks.csv"):
        _check_unique_values(df, name, "condition", _condition_ok(True), _condition_msg)
        # Familiarization and practice have no robot condition and trial 0; trials have both.
        is_trial = (df["phase"] == "trial").to_numpy()
        bad = np.flatnonzero(is_trial & (df["condition"] == "").to_numpy())
        if bad.size:
            raise ExportError(f"{name}, column 'condition', {_row(int(bad[0]))}: empty condition on a row of phase 'trial'")
        trial = df["trial"].to_numpy()
        bad = np.flatnonzero((is_trial & (trial < 1)) | (~is_trial & (trial != 0)))
        if bad.size:
            i = int(bad[0])
            raise ExportError(
                f"{name}, column 'trial', {_row(i)}: trial {trial[i]} on a row of phase {df['phase'].iloc[i]!r} "
                "(trials are numbered from 1; familiarization and practice rows have trial 0)"
            )
        _check_psi(df, name)
    elif name == "trials.csv":
        _check_unique_values(df, name, "condition", _condition_ok(False), _condition_msg)
        _check_psi(df, name)
        _check_unique_values(df, name, "status", lambda v: v in TRIAL_STATUSES, f"a status ({', '.join(TRIAL_STATUSES)})")
    elif name == "questionnaire.csv":
        _check_unique_values(df, name, "condition", _condition_ok(True), _condition_msg)
        if "row_type" in df.columns:
            _check_unique_values(df, name, "row_type", lambda v: v in ("item", "subscale"), "a row type (item, subscale)")
    if name == "samples.csv":
        _check_unique_values(df, name, "event", _events_ok, f"';'-separated events from {', '.join(EVENTS)}")
        _check_unique_values(df, name, "keys", _keys_ok, "movement keys (letters from 'WASD' in that order)")
    if name == "tasks.csv":
        for col in ("interrupted", "reached"):
            if col in df.columns:
                _check_unique_values(df, name, col, lambda v: v in (0, 1), "0 or 1")


def _where(pid: Any, trial: Any) -> str:
    return f"participant {pid}, trial {trial}"


def check_consistency(samples: pd.DataFrame, trials: pd.DataFrame, require_trials: bool) -> None:
    key = ["participant_id", "trial", "phase", "tick"]
    dup = samples.duplicated(key)
    if dup.any():
        i = int(np.flatnonzero(dup.to_numpy())[0])
        r = samples.iloc[i]
        raise ExportError(
            f"samples.csv, {_row(i)}: tick {r['tick']} appears twice in {_where(r['participant_id'], r['trial'])}, phase {r['phase']}"
        )
    tdup = trials.duplicated(["participant_id", "trial"])
    if tdup.any():
        i = int(np.flatnonzero(tdup.to_numpy())[0])
        raise ExportError(f"trials.csv, {_row(i)}: {_where(trials['participant_id'].iloc[i], trials['trial'].iloc[i])} is listed twice")
    in_trial = samples[samples["phase"] == "trial"]
    if require_trials and in_trial.empty:
        raise ExportError("samples.csv has no rows with phase 'trial': there is nothing to analyse")
    if require_trials and trials.empty:
        raise ExportError("trials.csv has no rows: there is nothing to analyse")
    conds = trials.set_index(["participant_id", "trial"])["condition"]
    seen = in_trial.groupby(["participant_id", "trial"], sort=True).agg(
        condition=("condition", "first"), n_cond=("condition", "nunique"), n_pole=("target", lambda t: int(sum(map(is_pole_target, t))))
    )
    for (pid, trial), r in seen.iterrows():
        if r["n_cond"] > 1:
            raise ExportError(f"samples.csv: {_where(pid, trial)} has more than one condition")
        if (pid, trial) not in conds.index:
            raise ExportError(f"samples.csv has rows for {_where(pid, trial)}, which trials.csv does not list")
        if conds[(pid, trial)] != r["condition"]:
            raise ExportError(f"{_where(pid, trial)} is {r['condition']!r} in samples.csv but {conds[(pid, trial)]!r} in trials.csv")
    if require_trials:
        for pid, trial, status in trials[["participant_id", "trial", "status"]].itertuples(index=False, name=None):
            if status != "done":
                continue
            if (pid, trial) not in seen.index:
                raise ExportError(f"trials.csv lists {_where(pid, trial)} as done, but samples.csv has no rows for it")
            if seen.loc[(pid, trial), "n_pole"] == 0:
                raise ExportError(f"samples.csv: {_where(pid, trial)} has no pole tasks (a_void needs at least one)")


def read_parquet_file(path: Path, name: str) -> pd.DataFrame:
    """samples.parquet as the frame _coerce gives for samples.csv (same dtypes, "" for empty text)."""
    import pyarrow.parquet as pq

    try:
        df = pq.read_table(path).to_pandas()
    except (OSError, ValueError) as e:  # pyarrow's ArrowInvalid is a ValueError
        raise ExportError(f"{path}: not a readable Parquet file ({str(e).strip()})") from None
    missing = [c for c in FILE_COLUMNS[name] if c not in df.columns]
    if missing:
        raise ExportError(f"{path.name}: missing column(s) {', '.join(repr(c) for c in missing)}")
    numeric = set(INT_COLUMNS[name]) | set(FLOAT_COLUMNS[name])
    for col in df.columns:
        v = df[col]
        if col in numeric:
            if v.dtype.kind not in "iuf":
                raise ExportError(f"{path.name}, column {col!r}: stored as {v.dtype}, not as numbers")
            arr = v.to_numpy(dtype=float)
            bad = np.flatnonzero(np.isinf(arr))
            if bad.size:
                raise ExportError(f"{path.name}, column {col!r}, {_row(int(bad[0]))}: {arr[bad[0]]!r} is not a finite number")
            required = col in INT_COLUMNS[name] or col in REQUIRED_FLOAT_COLUMNS[name]
            empty = np.flatnonzero(np.isnan(arr))
            if required and empty.size:
                raise ExportError(f"{path.name}, column {col!r}, {_row(int(empty[0]))}: empty value in a required column")
            if col in INT_COLUMNS[name]:
                if (arr % 1 != 0).any():
                    i = int(np.flatnonzero(arr % 1 != 0)[0])
                    raise ExportError(f"{path.name}, column {col!r}, {_row(i)}: {arr[i]!r} is not an integer")
                df[col] = v.astype(np.int64)
            else:
                df[col] = v.astype(np.float64)
        elif v.dtype.kind in "OSUT" or str(v.dtype).startswith("string"):
            df[col] = v.astype(object).where(v.notna(), "").astype(str)
    for col in REQUIRED_STRING_COLUMNS[name]:
        empty = np.flatnonzero((df[col].str.strip() == "").to_numpy())
        if empty.size:
            raise ExportError(f"{path.name}, column {col!r}, {_row(empty[0])}: empty value in a required column")
    return df
