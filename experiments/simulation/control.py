"""The still-robot control (docs/MODEL.md): where and how much a participant avoids a robot that stands.

Per pole task: the closest distance to the robot, and the share of the summed |sin alpha|
collected farther than 3 m from it. The participant's avoidance constants come from the
literature; this is their check against what they claim (avoidance near the robot, a
clearance of about a metre), with no psi condition involved.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.data.measures import frame_abs_sin
from experiments.data.schema import is_pole_target


def still_control(samples: pd.DataFrame, far: float = 3.0) -> dict[str, float]:
    """Mean closest passing distance per pole task and the share of |sin alpha| beyond `far` m."""
    closest, total, beyond = [], 0.0, 0.0
    s = samples[samples["phase"] == "trial"]
    for _, g in s.groupby(["participant_id", "trial", "task"], sort=False):
        if not is_pole_target(g["target"].iloc[0]):
            continue
        g = g.sort_values("tick")
        px, py = g["px"].to_numpy(), g["py"].to_numpy()
        d = np.hypot(px - g["rx"].to_numpy(), py - g["ry"].to_numpy())
        sin = frame_abs_sin(px, py, g["target_x"].to_numpy(), g["target_y"].to_numpy())
        ok = ~np.isnan(sin)
        closest.append(float(d.min()))
        total += float(sin[ok].sum())
        beyond += float(sin[ok & (d[:-1] > far)].sum())
    return {"n_pole_tasks": len(closest), "closest_mean": float(np.mean(closest)), "far_share": beyond / total if total else float("nan")}
