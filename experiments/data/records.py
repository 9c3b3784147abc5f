"""One logged tick as a `samples.csv` row (docs/DATA.md): the server and the simulation share it.

The server stores more of a tick than the core columns: the stick and what the page drew
(`SAMPLE_LIVE_COLUMNS`); `stored_row` builds that row, `with_drawn` fills the page's cells.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from experiments.data.schema import EVENT_SEPARATOR, EVENTS, SAMPLE_COLUMNS, SAMPLE_LIVE_COLUMNS, TICK_SECONDS
from model.trial import TickRecord

NAN = math.nan


def sample_row(
    rec: TickRecord,
    *,
    participant_id: str,
    trial: int,
    condition: str,
    psi: float | None,
    phase: str,
    wall_time: float,
    face_yaw: float | None = None,
    keys: str = "",
    extra_events: Iterable[str] = (),
) -> dict[str, Any]:
    """The row for `rec`, with `extra_events` (paused, resumed, focus_*, bumped) merged into `event`.

    On familiarization and practice rows `condition`, `psi` and the robot's state are
    empty (docs/DATA.md); the still robot's pose is still logged in practice.
    """
    in_trial = phase == "trial"
    events = {*extra_events, *rec.events}
    if not events.issubset(EVENTS):
        raise ValueError(f"unknown event {sorted(events.difference(EVENTS))}; known: {', '.join(EVENTS)}")
    p, r = rec.participant, rec.robot
    state = rec.robot_state if in_trial else None
    est = rec.robot_est if in_trial else None
    row = {
        "participant_id": participant_id,
        "trial": trial if in_trial else 0,
        "condition": condition if in_trial else "",
        "psi": (NAN if psi is None else psi) if in_trial else NAN,
        "phase": phase,
        "task": rec.task,
        "target": rec.target,
        "target_x": rec.target_xy[0],
        "target_y": rec.target_xy[1],
        "tick": rec.tick,
        "t": rec.tick * TICK_SECONDS,
        "wall_time": wall_time,
        "px": p.x,
        "py": p.y,
        "p_yaw": p.yaw,
        "p_face_yaw": p.yaw if face_yaw is None else face_yaw,
        "rx": r.x if r is not None else NAN,
        "ry": r.y if r is not None else NAN,
        "r_yaw": r.yaw if r is not None else NAN,
        "r_c": state[0] if state is not None else NAN,
        "r_a": state[1] if state is not None else NAN,
        "est_c": est[0] if est is not None else NAN,
        "est_a": est[1] if est is not None else NAN,
        "keys": keys,
        # Each event once, in the vocabulary's order (the order within a tick).
        "event": EVENT_SEPARATOR.join([e for e in EVENTS if e in events]),
    }
    assert tuple(row) == SAMPLE_COLUMNS
    return row


def sample_values(row: dict[str, Any]) -> tuple[Any, ...]:
    """The row's values in the core column order, empty cells as None (SQL NULL) rather than NaN."""
    # v != v only for NaN among the cells' types (str, int, float, None); half the time of isinstance + isnan.
    return tuple([None if v != v else v for v in row.values()])


#: Where the page's report goes in a stored row (the columns after the core and the stick).
DRAWN_COLUMNS = SAMPLE_LIVE_COLUMNS[2:]
DRAWN_START = len(SAMPLE_COLUMNS) + 2
DRAWN_EMPTY: tuple[None, ...] = (None,) * len(DRAWN_COLUMNS)


def stored_row(
    rec: TickRecord, *, participant_id: str, trial: int, condition: str, psi: float | None, phase: str, wall_time: float,
    face_yaw: float | None, keys: str, extra_events: Iterable[str], stick: tuple[float, float],
) -> tuple[Any, ...]:  # fmt: skip
    """The server's row for `rec`: the core columns (`sample_row`'s, empty cells as None), the
    stick (fwd, turn), and empty cells for what the page drew (`with_drawn` fills them)."""
    core = sample_row(
        rec, participant_id=participant_id, trial=trial, condition=condition, psi=psi, phase=phase, wall_time=wall_time,
        face_yaw=face_yaw, keys=keys, extra_events=extra_events,
    )  # fmt: skip
    return (*sample_values(core), *stick, *DRAWN_EMPTY)


def with_drawn(row: tuple[Any, ...], drawn: Sequence[float | None]) -> tuple[Any, ...]:
    """The row with the page's report of what it drew at the row's time (DRAWN_COLUMNS' order)."""
    assert len(drawn) == len(DRAWN_COLUMNS)
    return (*row[:DRAWN_START], *drawn)
