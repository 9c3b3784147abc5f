"""tasks.csv from samples.csv alone (docs/DATA.md), and the check of one against the other.

A task is the rows sharing (participant_id, trial, phase, task), ordered by tick.

* ``start_tick``/``end_tick``: its first and last tick.
* ``duration``: active time, ``(end_tick - start_tick + 1) * 0.05`` s. Ticks advance only in
  active time (a missed loop period still advances them; a pause does not), so this is
  the number of 50 ms periods the task spans.
* ``path_length``: the participant's summed step lengths between consecutive rows of the
  task, without the step into a row whose event has ``resumed`` (that one spans a pause).
  The step from the last row of one task to the first row of the next belongs to neither.
* ``a_void``: docs/DATA.md, Measures over the same frames (see ``experiments.data.measures``); NaN for the
  object.
* ``interrupted``: 1 if a row of the task has ``paused`` or ``resumed``.
* ``reached`` (after the core columns): 1 if a row has ``reached``, else 0 (skipped or
  aborted tasks).
* then the social-navigation metrics of ``experiments.data.navigation`` (``TASK_METRICS``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.data.measures import a_void, path_length
from experiments.data.navigation import TASK_METRICS, task_metrics
from experiments.data.schema import (
    TASK_COLUMNS,
    TASK_EXTRA_COLUMNS,
    TICK_SECONDS,
    ExportError,
    event_pattern,
    is_pole_target,
)

TASK_KEY = ("participant_id", "trial", "phase", "task")


def _has_event(events: pd.Series, *names: str) -> np.ndarray:
    return events.fillna("").astype(str).str.contains(event_pattern(*names), regex=True).to_numpy(dtype=bool)


def build_tasks(samples: pd.DataFrame) -> pd.DataFrame:
    """Derive tasks.csv rows (TASK_COLUMNS + ``reached``) from samples."""
    cols = list(TASK_COLUMNS) + list(TASK_EXTRA_COLUMNS)
    if samples.empty:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
    s = samples.sort_values([*TASK_KEY, "tick"], kind="stable").reset_index(drop=True)
    resumed = _has_event(s["event"], "resumed")
    pause = _has_event(s["event"], "paused", "resumed")
    reached = _has_event(s["event"], "reached")
    px, py = s["px"].to_numpy(float), s["py"].to_numpy(float)
    tx, ty = s["target_x"].to_numpy(float), s["target_y"].to_numpy(float)
    ticks = s["tick"].to_numpy(np.int64)
    pyaw = s["p_yaw"].to_numpy(float)
    rx, ry, ryaw = s["rx"].to_numpy(float), s["ry"].to_numpy(float), s["r_yaw"].to_numpy(float)

    # Group boundaries on the sorted frame; ngroup is stable with sort=False after sorting.
    gid = s.groupby(list(TASK_KEY), sort=False).ngroup().to_numpy()
    starts = np.flatnonzero(np.r_[True, gid[1:] != gid[:-1]])
    ends = np.r_[starts[1:], len(s)]

    rows = []
    for a, b in zip(starts, ends):
        first = s.iloc[a]
        valid = ~resumed[a + 1 : b]
        target = str(first["target"])
        rows.append(
            {
                "participant_id": first["participant_id"],
                "trial": int(first["trial"]),
                "condition": first["condition"],
                "psi": first["psi"],
                "phase": first["phase"],
                "task": int(first["task"]),
                "target": target,
                "start_tick": int(ticks[a]),
                "end_tick": int(ticks[b - 1]),
                "duration": (int(ticks[b - 1]) - int(ticks[a]) + 1) * TICK_SECONDS,
                "path_length": path_length(px[a:b], py[a:b], valid),
                "a_void": a_void(px[a:b], py[a:b], tx[a:b], ty[a:b], valid) if is_pole_target(target) else np.nan,
                "interrupted": int(pause[a:b].any()),
                "reached": int(reached[a:b].any()),
                **task_metrics(
                    px=px[a:b],
                    py=py[a:b],
                    p_yaw=pyaw[a:b],
                    rx=rx[a:b],
                    ry=ry[a:b],
                    r_yaw=ryaw[a:b],
                    ticks=ticks[a:b],
                    resumed=resumed[a:b],
                ),
            }
        )
    out = pd.DataFrame(rows, columns=cols)
    # Chronological order within a participant: trial 0 phases first, then trials.
    phase_rank = out["phase"].map({"familiarization": 0, "practice": 1, "trial": 2}).fillna(3)
    order = np.lexsort(
        (out["task"].to_numpy(), phase_rank.to_numpy(), out["trial"].to_numpy(), out["participant_id"].astype(str).to_numpy())
    )
    return out.iloc[order].reset_index(drop=True)


def _fmt(v: object) -> str:
    if isinstance(v, (float, np.floating)):
        return "empty" if np.isnan(v) else repr(float(v))
    if isinstance(v, np.integer):
        return str(int(v))
    return repr(v)


def _task_name(key: tuple) -> str:
    pid, trial, phase, task = key
    return f"participant {pid}, trial {trial}, phase {phase}, task {task}"


def compare_tasks(expected: pd.DataFrame, actual: pd.DataFrame, *, rtol: float = 1e-6, atol: float = 1e-12) -> None:
    """Raise ExportError naming the first task where tasks.csv (``actual``) disagrees with
    the tasks recomputed from samples.csv (``expected``)."""
    key = list(TASK_KEY)
    e = expected.set_index(key)
    a = actual.set_index(key)
    if a.index.has_duplicates:
        dup = a.index[a.index.duplicated()][0]
        raise ExportError(f"tasks.csv lists {_task_name(dup)} more than once")
    missing = e.index.difference(a.index, sort=False)
    if len(missing):
        raise ExportError(f"tasks.csv has no row for {_task_name(missing[0])}, which samples.csv contains")
    extra = a.index.difference(e.index, sort=False)
    if len(extra):
        raise ExportError(f"tasks.csv has a row for {_task_name(extra[0])}, which samples.csv does not contain")
    a = a.loc[e.index]
    exact = ["condition", "target", "start_tick", "end_tick", "interrupted"] + (["reached"] if "reached" in a.columns else [])
    close = ["duration", "path_length", "a_void", "psi"] + [c for c in TASK_METRICS if c in a.columns]
    for col in exact:
        ev, av = e[col].to_numpy(), a[col].to_numpy()
        bad = np.flatnonzero(ev != av)
        if bad.size:
            i = bad[0]
            raise ExportError(
                f"tasks.csv disagrees with samples.csv for {_task_name(e.index[i])}: "
                f"{col} is {_fmt(av[i])} in tasks.csv but {_fmt(ev[i])} recomputed from samples.csv"
            )
    for col in close:
        ev, av = e[col].to_numpy(float), a[col].to_numpy(float)
        both_nan = np.isnan(ev) & np.isnan(av)
        ok = both_nan | np.isclose(av, ev, rtol=rtol, atol=atol)
        bad = np.flatnonzero(~ok)
        if bad.size:
            i = bad[0]
            raise ExportError(
                f"tasks.csv disagrees with samples.csv for {_task_name(e.index[i])}: "
                f"{col} is {_fmt(av[i])} in tasks.csv but {_fmt(ev[i])} recomputed from samples.csv "
                f"(tolerance {rtol:g} relative)"
            )
