"""What a participant's page drew against what the server logged, row by row (`hai bench server`).

The page reports the pose it drew at each tick's time; the server logs the pose it
integrated from the page's input. At a network delay the two may differ near a key
change by what the participant walked or turned in that delay (the server hears the
change late and puts it back where it happened); everywhere else they should agree.
"""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from app.scene import FRAME_STALL
from model.params import DT, FieldConfig


def drawn_vs_logged(db: Path, pid: str, one_way_s: float) -> dict[str, Any]:
    """What the page drew against what the server logged, row by row, for one page.

    A row within one one-way delay of a key change (the logged keys change there: the
    server heard it that late) may differ by what the participant walked or turned in that
    delay; the bound is that plus 1 cm (or 1 degree). Every other row: 1 cm (1 degree).
    Rows at a stalled frame (`drawn_age` over `FRAME_STALL`) show the frozen frame, not the
    network's difference: they are counted apart (`stalled`)."""
    f = FieldConfig()
    with sqlite3.connect(db) as conn:
        rows = conn.execute(
            "SELECT tick, keys, px, py, p_yaw, drawn_x, drawn_y, drawn_yaw, drawn_age FROM samples WHERE participant_id = ? "
            "AND phase = 'familiarization' ORDER BY tick",
            (pid,),
        ).fetchall()
    if not rows:
        return {"rows": 0}
    ticks = np.array([r[0] for r in rows])
    changes = ticks[1:][np.array([a[1] != b[1] for a, b in zip(rows, rows[1:])], dtype=bool)] if len(rows) > 1 else ticks[:0]
    near_ticks = math.ceil(one_way_s / DT) + 1  # the change happened up to one_way before the row that shows it
    near, other, excess = [], [], []
    stalled = 0
    for r in rows:
        if r[5] is None:
            continue
        if r[8] > FRAME_STALL:
            stalled += 1
            continue
        d = math.hypot(r[5] - r[2], r[6] - r[3])
        dyaw = abs(math.atan2(math.sin(r[7] - r[4]), math.cos(r[7] - r[4])))
        before = changes[(changes >= r[0]) & (changes <= r[0] + near_ticks)]
        if len(before) and one_way_s > 0:
            near.append((d, dyaw))
            excess.append(max(d - (f.walk_speed * one_way_s + 0.01), math.degrees(dyaw) - (math.degrees(f.turn_speed * one_way_s) + 1.0)))
        else:
            other.append((d, dyaw))
    o = np.array(other) if other else np.zeros((0, 2))
    return {
        "rows": len(rows),
        "reported": len(near) + len(other) + stalled,
        "stalled": stalled,
        "near_change": len(near),
        "other_cm_p99": round(float(np.quantile(o[:, 0], 0.99)) * 100, 2) if len(o) else None,
        "other_deg_p99": round(math.degrees(float(np.quantile(o[:, 1], 0.99))), 2) if len(o) else None,
        "other_over_1cm_or_1deg": int(np.sum((o[:, 0] > 0.01) | (o[:, 1] > math.radians(1.0)))),
        "near_excess_cm_or_deg_max": round(max(excess), 2) if excess else None,
        "near_over_bound": int(sum(e > 0 for e in excess)),
    }
