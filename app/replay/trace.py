"""One logged trial as the replay page reads it: poses, robot state, tasks and events per tick."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel

#: The participant's view as the server draws it (app/live/view.py, app/settings.py).
from app.scene import POLE_HEIGHT, POLE_RADIUS
from app.settings import EYE_HEIGHT, HORIZONTAL_FOV_DEG
from experiments.data.schema import split_events

if TYPE_CHECKING:  # the frames come built: the server imports pandas only where it builds them
    import pandas as pd


class TraceError(ValueError):
    """The log has no such trial (a message for the experimenter, exit 2 on the CLI)."""


class TaskSpan(BaseModel):
    task: int
    target: str
    start: int  # index of its first row
    end: int  # index of its last row
    reached: bool


class Trace(BaseModel):
    participant_id: str
    trial: int
    condition: str
    status: str
    field: dict[str, Any]
    view: dict[str, float]
    t: list[float]
    tick: list[int]
    px: list[float]
    py: list[float]
    pyaw: list[float]
    pface: list[float]
    rx: list[float | None]
    ry: list[float | None]
    ryaw: list[float | None]
    r_c: list[float | None]
    r_a: list[float | None]
    est_c: list[float | None]
    est_a: list[float | None]
    target: list[str]
    target_x: list[float]
    target_y: list[float]
    keys: list[str]
    events: list[tuple[int, str]]  # (row index, event) for every event of the trial
    tasks: list[TaskSpan]


def _col(df: pd.DataFrame, name: str) -> list[float | None]:
    return [None if (v is None or (isinstance(v, float) and math.isnan(v))) else float(v) for v in df[name].tolist()]


def trial_trace(samples: pd.DataFrame, trials: pd.DataFrame, config: dict[str, Any], participant: str, trial: int) -> Trace:
    rows = samples[(samples["participant_id"] == participant) & (samples["phase"] == "trial") & (samples["trial"] == trial)]
    if rows.empty:
        have = sorted(
            {(str(p), int(t)) for p, t in samples.loc[samples["phase"] == "trial", ["participant_id", "trial"]].itertuples(index=False)}
        )
        listed = ", ".join(f"{p} trial {t}" for p, t in have[:12]) or "none"
        raise TraceError(f"no rows for participant {participant!r} trial {trial} (trials in this log: {listed})")
    rows = rows.sort_values("tick", kind="stable").reset_index(drop=True)
    meta = trials[(trials["participant_id"] == participant) & (trials["trial"] == trial)]
    status = str(meta["status"].iloc[0]) if not meta.empty else ""
    field = dict(config.get("field") or {})
    events: list[tuple[int, str]] = [(i, e) for i, cell in enumerate(rows["event"].astype(str)) for e in split_events(cell)]
    tasks = []
    for task, g in rows.groupby("task", sort=True):
        idx = g.index
        tasks.append(TaskSpan(task=int(task), target=str(g["target"].iloc[0]), start=int(idx[0]), end=int(idx[-1]),
                              reached=bool(g["event"].astype(str).str.contains("reached").any())))  # fmt: skip
    return Trace(
        participant_id=participant, trial=trial, condition=str(rows["condition"].iloc[0]), status=status,
        field={"width": field.get("width", 16.0), "height": field.get("height", 12.0), "poles": field.get("poles", {}),
               "home": field.get("home", [0.0, 0.0]),
               **({"object_offset": field["object_offset"]} if "object_offset" in field else {})},
        view={"eye_height": EYE_HEIGHT, "fov_deg": HORIZONTAL_FOV_DEG, "pole_radius": POLE_RADIUS, "pole_height": POLE_HEIGHT},
        t=[float(v) for v in rows["t"]], tick=[int(v) for v in rows["tick"]],
        px=_col(rows, "px"), py=_col(rows, "py"), pyaw=_col(rows, "p_yaw"), pface=_col(rows, "p_face_yaw"),
        rx=_col(rows, "rx"), ry=_col(rows, "ry"), ryaw=_col(rows, "r_yaw"),
        r_c=_col(rows, "r_c"), r_a=_col(rows, "r_a"), est_c=_col(rows, "est_c"), est_a=_col(rows, "est_a"),
        target=[str(v) for v in rows["target"]], target_x=_col(rows, "target_x"), target_y=_col(rows, "target_y"),
        keys=[str(v) for v in rows["keys"]], events=events, tasks=tasks,
    )  # type: ignore[arg-type]  # fmt: skip
