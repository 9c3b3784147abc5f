"""`experiments/simulation/resimulate.py` on trials driven through the server's own flow: pauses,
missed ticks, a skipped task and a restart of the server are re-run as the server ran them."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from app.flow import ParticipantFlow, Step, StepKind
from app.schemas import LastSample
from experiments.data.schema import SERVER_SAMPLE_COLUMNS, TRIAL_COLUMNS, split_events
from experiments.simulation.resimulate import resimulate
from flows import SETTINGS, Clock, snapshot, start

TRIAL1 = Step(StepKind.TRIAL, 1)


def _trial_frame(flow: ParticipantFlow) -> pd.DataFrame:
    plan = flow.plan.phase(TRIAL1)
    cond = plan.condition
    row = [flow.pid, 1, cond.label, cond.psi, None if cond.kind == "rw" else cond.c0, None if cond.kind == "rw" else cond.a0,
           plan.seed, "aborted", "", "", 0, 0, 0, 0]  # fmt: skip
    return pd.DataFrame([row], columns=list(TRIAL_COLUMNS)).astype({"robot_c0": float, "robot_a0": float, "psi": float})


def _frame(rows: list[tuple]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=list(SERVER_SAMPLE_COLUMNS))
    for c in ("psi", "rx", "ry", "r_yaw", "r_c", "r_a", "est_c", "est_a"):
        df[c] = df[c].astype(float)
    df["event"] = df["event"].fillna("")
    return df


def _walk(flow: ParticipantFlow, clock: Clock, rows: list[tuple], n: int, keys: str = "W") -> None:
    flow.key_change(keys, clock.mono)
    for _ in range(n):
        res = flow.tick(*clock.tick())
        rows.append(res.row.cells())
        if res.transition is not None:
            flow.accept(res.transition)
            return


def _drive(conditions: str) -> tuple[ParticipantFlow, list[tuple], Clock]:
    """Walk, pause and resume, miss ticks, skip a task; the rows as the server logs them."""
    flow, _ = ParticipantFlow.restore(snapshot(conditions, skip_familiarization=True, skip_practice=True), SETTINGS, 0.0)
    clock = Clock()
    start(flow, clock)
    rows: list[tuple] = []
    _walk(flow, clock, rows, 30)
    _walk(flow, clock, rows, 10, "WA")
    assert flow.request_pause()
    _walk(flow, clock, rows, 1)  # the `paused` row; the flow is paused
    start(flow, clock)  # Continue: robot home, next row `resumed`
    _walk(flow, clock, rows, 15, "WD")
    flow.skip_periods(3)  # the loop missed three periods
    clock.mono += 0.15
    _walk(flow, clock, rows, 15)
    assert flow.skip_task()
    _walk(flow, clock, rows, 25, "W")
    return flow, rows, clock


@pytest.mark.parametrize("conditions", ["psi=0.01", "RW"])
def test_pauses_missed_ticks_and_skips_resimulate_exactly(conditions: str) -> None:
    flow, rows, _ = _drive(conditions)
    df = _frame(rows)
    events = [set(split_events(e)) for e in df["event"]]
    assert any("paused" in e for e in events) and any("resumed" in e for e in events) and any("skipped" in e for e in events)
    assert (df["tick"].diff().dropna() > 1).any()  # the missed periods left a gap
    (check,) = resimulate(df, _trial_frame(flow), SETTINGS.experiment_config())
    assert check.matches, (check.max_dev, check.problems)
    assert check.max_abs_dev == 0.0 and check.restarts == 0


def test_a_server_restart_is_recognised_and_reproduced() -> None:
    """After a restart the trial continues from its last committed row with a rebuilt robot."""
    flow, rows, clock = _drive("RW")
    last = rows[-1]
    col = {c: i for i, c in enumerate(SERVER_SAMPLE_COLUMNS)}
    stored = LastSample(task=last[col["task"]], tick=last[col["tick"]], px=last[col["px"]], py=last[col["py"]],
                        p_yaw=last[col["p_yaw"]], events=split_events(last[col["event"]] or ""))  # fmt: skip
    resumes = sum("resumed" in (r[col["event"]] or "") for r in rows)
    snap = snapshot("RW", skip_familiarization=True, skip_practice=True, step=TRIAL1,
                    statuses={TRIAL1: "running"}, last={TRIAL1: stored}, resumes={TRIAL1: resumes})  # fmt: skip
    again, _ = ParticipantFlow.restore(snap, SETTINGS, 0.0)
    start(again, clock)
    _walk(again, clock, rows, 20, "W")
    df = _frame(rows)
    (check,) = resimulate(df, _trial_frame(flow), SETTINGS.experiment_config())
    assert check.matches, (check.max_dev, check.problems)
    assert check.restarts == 1


def test_a_changed_robot_value_is_a_mismatch() -> None:
    flow, rows, _ = _drive("psi=0.01")
    df = _frame(rows)
    df.loc[len(df) // 2, "r_c"] += 1e-6
    (check,) = resimulate(df, _trial_frame(flow), SETTINGS.experiment_config())
    assert not check.matches and check.worst_column == "r_c"
    assert check.max_abs_dev == pytest.approx(1e-6, rel=1e-3) and math.isfinite(check.max_abs_dev)
