"""What makes an export folder describe itself: ``codebook.csv``, a Psych-DS
``dataset_description.json`` and a Frictionless ``datapackage.json``, all generated from
the one column catalogue in ``experiments.data.schema.FILES`` and from the frames actually written.

A column the catalogue does not declare (docs/DATA.md lets files carry more columns) is
listed too, with its inferred type and a description saying it is not declared, so the
codebook names every column of every file and nothing else.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pandas as pd

from experiments.data.schema import CODEBOOK_COLUMNS, CODEBOOK_FILE, FILES, Column

#: Frictionless Data Package (datapackage.org) v1, tabular: every CSV file with its Table Schema.
DATAPACKAGE_FILE = "datapackage.json"

#: Psych-DS (psych-ds.github.io) dataset_description.json is schema.org JSON-LD.
PSYCHDS_SCHEMA_VERSION = "Psych-DS 0.1.0"
#: A file written in another format keeps the columns of its CSV twin.
SCHEMA_KEY = {"samples.parquet": "samples.csv"}


def _inferred(name: str, s: pd.Series) -> Column:
    kind = s.dtype.kind
    type_ = "integer" if kind in "iub" else "number" if kind == "f" else "string"
    return Column(name, type_, "Not declared in experiments/data/schema.py: passed through by the writer", spec=False)  # type: ignore[arg-type]


def columns_of(file: str, df: pd.DataFrame) -> list[Column]:
    """The catalogue's Column for each column of ``df`` as written to ``file``, in order."""
    declared = {c.name: c for c in FILES.get(SCHEMA_KEY.get(file, file), ())}
    return [declared.get(str(col)) or _inferred(str(col), df[col]) for col in df.columns]


def _allowed(c: Column) -> str:
    if c.allowed:
        return c.allowed
    if c.minimum is None and c.maximum is None:
        return ""
    if c.maximum is None:
        return f">= {c.minimum:g}"
    if c.minimum is None:
        return f"<= {c.maximum:g}"
    return f"{c.minimum:g} to {c.maximum:g}"


def _row(file: str, c: Column) -> dict[str, Any]:
    return {
        "file": file, "variable": c.name, "description": c.description, "type": c.type, "unit": c.unit,
        "allowed": _allowed(c), "required": int(c.required or c.type == "integer"),
    }


def codebook(frames: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """codebook.csv for the files ``frames`` (file name -> the frame written), itself included."""
    rows = [_row(file, c) for file, df in frames.items() for c in columns_of(file, df)]
    rows += [_row(CODEBOOK_FILE, c) for c in CODEBOOK_COLUMNS]
    return pd.DataFrame(rows, columns=[c.name for c in CODEBOOK_COLUMNS])


def dataset_description(frames: Mapping[str, pd.DataFrame], meta: Mapping[str, Any]) -> dict[str, Any]:
    """Psych-DS dataset_description.json: a schema.org Dataset whose ``variableMeasured``
    lists every column name of the data files once, as a PropertyValue."""
    seen: dict[str, dict[str, Any]] = {}
    where: dict[str, list[str]] = {}
    for file, df in frames.items():
        for c in columns_of(file, df):
            where.setdefault(c.name, []).append(file)
            if c.name in seen:
                continue
            pv: dict[str, Any] = {"@type": "PropertyValue", "name": c.name, "description": c.description}
            if c.unit:
                pv["unitText"] = c.unit
            if c.minimum is not None:
                pv["minValue"] = c.minimum
            if c.maximum is not None:
                pv["maxValue"] = c.maximum
            if c.allowed:
                pv["valueReference"] = c.allowed
            pv["naValues"] = "" if not (c.required or c.type == "integer") else []
            seen[c.name] = pv
    for name, pv in seen.items():
        pv["description"] += f" (in {', '.join(where[name])})"
    source = meta.get("source") or meta.get("config", {}).get("source") or "hai"
    return {
        "@context": "https://schema.org/",
        "@type": "Dataset",
        "name": f"Spatial human-robot interaction export ({source})",
        "description": (
            "Trajectories of a participant and a robot logged at 20 Hz in a browser-based field, per-task measures, "
            "trial records, questionnaire answers and scores, and pseudonymous participant records, as written by the "
            "hai platform. codebook.csv describes every column; meta.json holds the configuration and its hash."
        ),
        "schemaVersion": PSYCHDS_SCHEMA_VERSION,
        "dateCreated": meta.get("export_time"),
        "version": meta.get("software_version"),
        "keywords": ["human-robot interaction", "proxemics", "social navigation", "approach/avoidance", "virtual field"],
        "variableMeasured": list(seen.values()),
    }


def _field(c: Column) -> dict[str, Any]:
    """A Table Schema field: the column's type, description, unit and constraints."""
    field: dict[str, Any] = {"name": c.name, "type": c.type, "description": c.description}
    if c.unit:
        field["unit"] = c.unit  # not a Table Schema property; kept as the codebook's (SI) unit
    constraints: dict[str, Any] = {}
    if c.required or c.type == "integer":
        constraints["required"] = True
    if c.minimum is not None:
        constraints["minimum"] = int(c.minimum) if c.type == "integer" else c.minimum
    if c.maximum is not None:
        constraints["maximum"] = int(c.maximum) if c.type == "integer" else c.maximum
    if c.enum:
        constraints["enum"] = list(c.enum)
    if c.pattern:
        constraints["pattern"] = c.pattern
    if constraints:
        field["constraints"] = constraints
    return field


def _resource(file: str, columns: list[Column]) -> dict[str, Any]:
    parquet = file.endswith(".parquet")
    return {
        "name": file.rsplit(".", 1)[0].replace("_", "-"), "path": file, "profile": "tabular-data-resource",
        "format": "parquet" if parquet else "csv", "mediatype": "application/vnd.apache.parquet" if parquet else "text/csv",
        **({} if parquet else {"encoding": "utf-8"}),
        # An empty cell is a missing value (docs/DATA.md): NaN for numbers, "" for strings.
        "schema": {"fields": [_field(c) for c in columns], "missingValues": [""]},
    }


def datapackage(frames: Mapping[str, pd.DataFrame], meta: Mapping[str, Any]) -> dict[str, Any]:
    """datapackage.json for the files ``frames`` (file name -> the frame written) and codebook.csv."""
    resources = [_resource(file, columns_of(file, df)) for file, df in frames.items()]
    resources.append(_resource(CODEBOOK_FILE, list(CODEBOOK_COLUMNS)))
    source = meta.get("source") or meta.get("config", {}).get("source") or "hai"
    package: dict[str, Any] = {
        "profile": "tabular-data-package",
        "name": "hai-export",
        "title": f"Spatial human-robot interaction export ({source})",
        "description": "As written by the hai platform: codebook.csv describes every column in words, meta.json holds the configuration and its hash.",
        "resources": resources,
    }
    if meta.get("export_time"):
        package["created"] = meta["export_time"]
    if meta.get("software_version"):
        package["version"] = str(meta["software_version"])
    return package
