"""A log to re-run, fit or replay: an export folder, or a data folder's live database."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.cli.common import fail, load_settings

if TYPE_CHECKING:  # pandas only when a log is opened: every `hai` command imports this module
    import pandas as pd


@dataclass(frozen=True)
class Log:
    samples: pd.DataFrame
    trials: pd.DataFrame
    config: dict[str, Any]  # meta.json's config: what the trials ran with
    source: str  # the folder, and which kind it is


def open_log(path: Path) -> Log:
    """An export folder (meta.json, also inside a BIDS export) or a data folder with a
    database; anything else is one clear error (exit 2)."""
    from experiments.data.export import read_export
    from experiments.data.schema import InputError

    if not path.is_dir():
        fail(f"{path}: no such folder (give an export folder or a data folder)")
    if (path / "meta.json").is_file() or (path / "sourcedata" / "hai" / "meta.json").is_file():
        try:
            ex = read_export(path, require_trials=False)
        except InputError as e:
            fail(str(e))
        return Log(ex.samples, ex.trials, dict(ex.meta.config), f"{path} (export)")
    settings = load_settings(data=path)
    if not settings.db_path.exists():
        fail(f"{path}: neither an export folder (no meta.json) nor a data folder (no {settings.db_path.name})")
    from app.store import Store

    store = Store(settings)
    try:
        frames, meta = store.frames(), store.meta()
    finally:
        store.close()
    return Log(frames["samples"], frames["trials"], meta["config"], f"{path} (live database)")
