"""One logged tick as a typed `samples.csv` row (docs/DATA.md): the server and the simulation share it.

`Sample` is a row in the core columns; the server stores more of a tick (`StoredRow`): the
stick, and what the page drew (`Drawn`, filled when its report comes). Each record's fields are
the columns of experiments/data/schema.py's codebook in its order, with their types; the
import below checks that the two agree, so a column is named, typed and described once each.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, NamedTuple, get_type_hints

from experiments.data.schema import EVENT_SEPARATOR, EVENTS, FILES, SAMPLE_COLUMNS, SAMPLE_LIVE_COLUMNS, TICK_SECONDS
from model.trial import TickRecord

NAN = math.nan


class Sample(NamedTuple):
    """A samples.csv row in the core columns; an empty number is NaN, an empty string ""."""

    participant_id: str
    trial: int
    condition: str
    psi: float
    phase: str
    task: int
    target: str
    target_x: float
    target_y: float
    tick: int
    t: float
    wall_time: float
    px: float
    py: float
    p_yaw: float
    p_face_yaw: float
    rx: float
    ry: float
    r_yaw: float
    r_c: float
    r_a: float
    est_c: float
    est_a: float
    keys: str
    event: str


class Drawn(NamedTuple):
    """The page's report of what it drew at a row's time; `None` where it drew no robot or is
    not in a headset."""

    drawn_x: float
    drawn_y: float
    drawn_yaw: float
    drawn_face_yaw: float
    drawn_rx: float | None
    drawn_ry: float | None
    drawn_r_yaw: float | None
    drawn_age: float
    head_x: float | None
    head_y: float | None
    head_z: float | None
    head_qw: float | None
    head_qx: float | None
    head_qy: float | None
    head_qz: float | None


class StoredRow(NamedTuple):
    """The server's row of a tick: the sample, the stick at the tick's end (fractions of the
    keyboard's speeds), and the page's report once it came (`NOT_DRAWN` until then). `head`
    is the sample's and the stick's cells, made with the row (`stored_row`): the store's row
    is `head + drawn`, with nothing to convert when it goes."""

    sample: Sample
    stick_fwd: float
    stick_turn: float
    drawn: Drawn
    head: tuple[Any, ...]

    def cells(self) -> tuple[Any, ...]:
        """The values in the stored column order (schema.SERVER_SAMPLE_COLUMNS), empty cells as
        None (SQL NULL) rather than NaN."""
        return self.head + self.drawn


#: A row's `drawn` before (or without) the page's report: every cell empty.
NOT_DRAWN = Drawn(*(None,) * len(Drawn._fields))  # type: ignore[arg-type]
_PYTHON_TYPE = {"string": str, "integer": int, "number": float}


def _check_against_the_codebook() -> None:
    """Each record's fields are the codebook's columns, in its order and of its types."""
    columns = {c.name: c for c in FILES["samples.csv"]}
    for record, names in ((Sample, SAMPLE_COLUMNS), (Drawn, SAMPLE_LIVE_COLUMNS[2:])):
        if record._fields != names:
            raise RuntimeError(f"{record.__name__}'s fields {record._fields} are not the codebook's columns {names}")
        for name, hint in get_type_hints(record).items():
            want = _PYTHON_TYPE[columns[name].type]
            if hint is not want and hint != (want | None):
                raise RuntimeError(f"{record.__name__}.{name} is {hint}, the codebook says {columns[name].type}")
    if SAMPLE_LIVE_COLUMNS[:2] != ("stick_fwd", "stick_turn"):
        raise RuntimeError(f"the codebook's live columns begin {SAMPLE_LIVE_COLUMNS[:2]}, StoredRow's with the stick")


_check_against_the_codebook()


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
) -> Sample:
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
    return Sample(
        participant_id=participant_id,
        trial=trial if in_trial else 0,
        condition=condition if in_trial else "",
        psi=(NAN if psi is None else psi) if in_trial else NAN,
        phase=phase,
        task=rec.task,
        target=rec.target,
        target_x=rec.target_xy[0],
        target_y=rec.target_xy[1],
        tick=rec.tick,
        t=rec.tick * TICK_SECONDS,
        wall_time=wall_time,
        px=p.x,
        py=p.y,
        p_yaw=p.yaw,
        p_face_yaw=p.yaw if face_yaw is None else face_yaw,
        rx=r.x if r is not None else NAN,
        ry=r.y if r is not None else NAN,
        r_yaw=r.yaw if r is not None else NAN,
        r_c=state[0] if state is not None else NAN,
        r_a=state[1] if state is not None else NAN,
        est_c=est[0] if est is not None else NAN,
        est_a=est[1] if est is not None else NAN,
        keys=keys,
        # Each event once, in the vocabulary's order (the order within a tick).
        event=EVENT_SEPARATOR.join([e for e in EVENTS if e in events]),
    )


def stored_row(
    rec: TickRecord, *, participant_id: str, trial: int, condition: str, psi: float | None, phase: str, wall_time: float,
    face_yaw: float | None, keys: str, extra_events: Iterable[str], stick: tuple[float, float],
) -> StoredRow:  # fmt: skip
    """The server's row for `rec`: `sample_row`'s sample and the stick (fwd, turn); what the
    page drew comes later (`row._replace(drawn=...)`)."""
    core = sample_row(
        rec, participant_id=participant_id, trial=trial, condition=condition, psi=psi, phase=phase, wall_time=wall_time,
        face_yaw=face_yaw, keys=keys, extra_events=extra_events,
    )  # fmt: skip
    # v != v only for NaN among the cells' types (str, int, float, None).
    head = (*[None if v != v else v for v in core], *stick)
    return StoredRow(core, stick[0], stick[1], NOT_DRAWN, head)

