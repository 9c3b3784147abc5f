"""The behavioural measures of docs/DATA.md, Measures (paper §3.5).

A *frame* t is the step from sample t to sample t+1 of one task. Its movement is
``p_{t+1} - p_t``; the direction to the target is taken at the frame's start,
``target_t - p_t``. ``valid_mask[t]`` (length n-1) is False for frames that must not count,
e.g. the frame across a pause (the sample t+1 carries the ``resumed`` event).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pandas as pd

from experiments.data.schema import MIN_FRAME_MOVE, is_pole_target

ArrayLike = npt.ArrayLike


def _frames(
    px: ArrayLike, py: ArrayLike, valid_mask: ArrayLike | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    x = np.asarray(px, dtype=float)
    y = np.asarray(py, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError("px and py must be 1-D arrays of equal length")
    n_frames = max(len(x) - 1, 0)
    valid = np.ones(n_frames, dtype=bool) if valid_mask is None else np.asarray(valid_mask, dtype=bool)
    if valid.shape != (n_frames,):
        raise ValueError(f"valid_mask must have one entry per frame ({n_frames}), got shape {valid.shape}")
    return x, y, np.diff(x), np.diff(y), valid


def frame_abs_sin(
    px: ArrayLike, py: ArrayLike, target_x: ArrayLike, target_y: ArrayLike, valid_mask: ArrayLike | None = None
) -> np.ndarray:
    """|sin alpha_t| per frame, NaN for frames that are skipped.

    Skipped: invalid frames, frames moving less than 1 mm, and frames starting exactly at
    the target (no direction to it).
    """
    x, y, dx, dy, valid = _frames(px, py, valid_mask)
    tx = np.asarray(target_x, dtype=float)[:-1] if len(x) else np.asarray([], float)
    ty = np.asarray(target_y, dtype=float)[:-1] if len(x) else np.asarray([], float)
    ux, uy = tx - x[:-1], ty - y[:-1]
    move = np.hypot(dx, dy)
    dist = np.hypot(ux, uy)
    use = valid & (move >= MIN_FRAME_MOVE) & (dist > 0)
    out = np.full(dx.shape, np.nan)
    # |sin| of the angle between two vectors = |cross| / (|a| |b|); no arctan needed.
    out[use] = np.abs(dx[use] * uy[use] - dy[use] * ux[use]) / (move[use] * dist[use])
    return out


def a_void(px: ArrayLike, py: ArrayLike, target_x: ArrayLike, target_y: ArrayLike, valid_mask: ArrayLike | None = None) -> float:
    """Mean of |sin alpha_t| over the task's counted frames (docs/DATA.md, Measures); NaN if none count."""
    s = frame_abs_sin(px, py, target_x, target_y, valid_mask)
    s = s[~np.isnan(s)]
    return float(s.mean()) if s.size else float("nan")


def path_length(px: ArrayLike, py: ArrayLike, valid_mask: ArrayLike | None = None) -> float:
    """Sum of step lengths over valid frames (every step counts, however small)."""
    _, _, dx, dy, valid = _frames(px, py, valid_mask)
    return float(np.hypot(dx, dy)[valid].sum())


PER_TRIAL_COLUMNS = ("participant_id", "trial", "condition", "psi", "a_void", "movement", "n_pole", "n_object")


def per_trial(tasks: pd.DataFrame) -> pd.DataFrame:
    """One row per trial: mean a_void of its pole tasks, mean movement of its object tasks.

    Only ``phase == "trial"`` rows count. Pole tasks whose a_void is NaN (no counted frame)
    are left out of the mean; a trial without object tasks gets movement NaN. Selecting
    tasks (reached, not interrupted, ...) is the caller's business.
    """
    t = tasks[tasks["phase"] == "trial"]
    rows = []
    for (pid, trial), g in t.groupby(["participant_id", "trial"], sort=True):
        pole = g["target"].map(is_pole_target).astype(bool)
        av = g.loc[pole, "a_void"].dropna()
        mv = g.loc[~pole, "path_length"].dropna()
        rows.append(
            {
                "participant_id": pid,
                "trial": int(trial),
                "condition": g["condition"].iloc[0],
                "psi": g["psi"].iloc[0],
                "a_void": float(av.mean()) if len(av) else np.nan,
                "movement": float(mv.mean()) if len(mv) else np.nan,
                "n_pole": int(len(av)),
                "n_object": int(len(mv)),
            }
        )
    return pd.DataFrame(rows, columns=list(PER_TRIAL_COLUMNS))
