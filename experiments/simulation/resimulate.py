"""Re-simulation: re-run each logged trial's robot tick by tick and compare it with the log.

The server and the headless simulation drive the same `model/trial.py` `PhaseRun`; here it
is driven by the logged participant poses, with the robot rebuilt from the export alone
(the trial's seed and condition in trials.csv, the configuration in meta.json). Every
robot column must come out as logged (docs/RESIMULATE.md says what "as the server
handles them" means for pauses, missed ticks, skips and restarts).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field as dc_field
from typing import Any

import numpy as np
import pandas as pd

from experiments.data.schema import split_events
from model.condition import Condition
from model.geometry import Pose
from model.params import FieldConfig
from model.protocol import robot_seed, trial_targets
from model.robots import RobotConfig, make_robot
from model.trial import PhaseRun, TickRecord

#: The robot's columns compared with the log, and the tolerance (same code, same numbers).
COLUMNS = ("rx", "ry", "r_yaw", "r_c", "r_a", "est_c", "est_a")
CHECKED = (*COLUMNS, "target_x", "target_y")
TOLERANCE = 1e-9
#: Events the phase engine decides (the others come from the page or the server's loop).
ENGINE_EVENTS = ("task_start", "reached")


class ResimulationError(ValueError):
    """The export does not hold what a re-run needs (bad input, not a mismatch)."""


@dataclass
class TrialCheck:
    participant_id: str
    trial: int
    condition: str
    rows: int
    max_dev: dict[str, float]  # per column of CHECKED, over the trial's rows
    problems: list[str] = dc_field(default_factory=list)  # structural: events, ticks, tasks
    restarts: int = 0  # resumes where the server had rebuilt the robot (a restart)
    records: list[TickRecord] = dc_field(default_factory=list, repr=False)

    @property
    def max_abs_dev(self) -> float:
        return max(self.max_dev.values(), default=0.0)

    @property
    def worst_column(self) -> str:
        worst = max(self.max_dev, key=lambda c: self.max_dev[c]) if self.max_dev else ""
        return worst if worst and self.max_dev[worst] > 0 else "-"

    @property
    def matches(self) -> bool:
        return not self.problems and self.max_abs_dev <= TOLERANCE


# --- the configuration of a trial, from meta.json ------------------------------------------------


def field_of(config: dict[str, Any]) -> FieldConfig:
    raw = config.get("field")
    if not isinstance(raw, dict):
        return FieldConfig()
    # The server adds display keys (eye height, field of view) that are not the model's.
    return FieldConfig.model_validate({k: v for k, v in raw.items() if k in FieldConfig.model_fields})


def robot_of(config: dict[str, Any], condition: str, c0: float, a0: float) -> RobotConfig:
    """The robot of one trial: a simulated export lists it per condition, the server's
    configuration holds the robot settings and trials.csv the condition's start state."""
    cond = Condition.parse(condition, label=True)
    kind = cond.robot
    robot = config.get("robot") or {}
    if config.get("source") == "simulation":
        if condition not in robot:
            raise ResimulationError(f"meta.json: config.robot has no entry for condition {condition}")
        return kind.load(robot[condition])
    if kind.has_state:
        if math.isnan(c0) or math.isnan(a0):
            raise ResimulationError(f"trials.csv: condition {condition} without robot_c0/robot_a0")
        cond = cond.model_copy(update={"c0": c0, "a0": a0})
    return kind.configure(cond, kind.options(robot))


# --- one trial --------------------------------------------------------------------------------


def _dev(logged: float, again: float) -> float:
    ln, an = math.isnan(logged), math.isnan(again)
    if ln and an:
        return 0.0
    if ln or an:
        return math.inf
    return abs(logged - again)


def _record_values(rec: TickRecord) -> dict[str, float]:
    nan = math.nan
    r, s, e = rec.robot, rec.robot_state, rec.robot_est
    return {
        "rx": r.x if r else nan,
        "ry": r.y if r else nan,
        "r_yaw": r.yaw if r else nan,
        "r_c": s[0] if s else nan,
        "r_a": s[1] if s else nan,
        "est_c": e[0] if e else nan,
        "est_a": e[1] if e else nan,
        "target_x": rec.target_xy[0],
        "target_y": rec.target_xy[1],
    }


def _row_dev(row: Any, rec: TickRecord) -> dict[str, float]:
    again = _record_values(rec)
    return {c: _dev(float(getattr(row, c)), again[c]) for c in CHECKED}


def resimulate_trial(rows: pd.DataFrame, trial: Any, config: dict[str, Any], *, keep_records: bool = False) -> TrialCheck:
    """Re-run one trial from its logged rows (samples of phase `trial`, in tick order)."""
    field = field_of(config)
    label = str(trial.condition)
    cfg = robot_of(config, label, float(trial.robot_c0), float(trial.robot_a0))
    seed, number = int(trial.seed), int(trial.trial)

    def new_robot(restarts: int) -> Any:
        return make_robot(cfg, field, np.random.default_rng(robot_seed(seed, number, restarts)))

    targets = trial_targets(seed, field)
    run = PhaseRun(targets, field, new_robot(0), Pose(*field.start))
    check = TrialCheck(str(trial.participant_id), number, label, len(rows), {c: 0.0 for c in CHECKED})
    resumes = 0  # `resumed` rows so far: the server's stored count at a restart
    prev_events: set[str] = set()
    for row in rows.itertuples(index=False):
        where = f"tick {int(row.tick)}"
        if run.done:
            check.problems.append(f"{where}: a row after the trial's last task")
            break
        if int(row.tick) < run.tick:
            check.problems.append(f"{where}: tick goes backwards (expected >= {run.tick})")
            break
        events = set(split_events(str(row.event)))
        if row.target != run.target or int(row.task) != run.task_index + 1:
            check.problems.append(
                f"{where}: task {int(row.task)} {row.target}, the seed's plan says task {run.task_index + 1} {run.target}"
            )
            break
        pose = Pose(float(row.px), float(row.py), float(row.p_yaw))
        if "resumed" in events:
            rec, run, rebuilt = _resume(run, pose, int(row.tick), "skipped" in events, row, prev_events, new_robot, resumes)
            check.restarts += rebuilt
            resumes += 1
        else:
            run.tick = int(row.tick)  # a missed period advances the tick; the robot does not step
            if "skipped" in events:
                run.skip()
            rec = run.step(pose)
        for c, d in _row_dev(row, rec).items():
            check.max_dev[c] = max(check.max_dev[c], d)
        mine = {e for e in ENGINE_EVENTS if e in rec.events}
        theirs = {e for e in ENGINE_EVENTS if e in events}
        if mine != theirs:
            check.problems.append(f"{where}: events {sorted(theirs)} logged, {sorted(mine)} re-simulated")
        if keep_records:
            check.records.append(rec)
        prev_events = events
    return check


def _resume(
    run: PhaseRun, pose: Pose, tick: int, skipped: bool, row: Any, prev: set[str], new_robot: Any, resumes: int
) -> tuple[TickRecord, PhaseRun, bool]:
    """A row after a pause: the robot goes home (docs/PROTOCOL.md, "Pause, resume, reload"). After a `paused` row it is the
    same robot; without one (the server stopped, or its loop failed) the server may have
    rebuilt the trial from its log with fresh draws: whichever the row shows."""
    same = copy.deepcopy(run) if "paused" not in prev else run
    same.tick = tick
    same.interrupt()
    if skipped:
        same.skip()
    rec = same.step(pose)
    if "paused" in prev or max(_row_dev(row, rec).values()) <= TOLERANCE:
        return rec, same, False
    rebuilt = PhaseRun(run.targets, run.field, new_robot(resumes), run.participant)
    rebuilt.resume_at(run.task_index, tick, run.participant, mid_task=run.started)
    rebuilt.interrupt()  # the restored trial is paused; its Continue sends the robot home again
    if skipped:
        rebuilt.skip()
    rec2 = rebuilt.step(pose)
    if max(_row_dev(row, rec2).values()) <= TOLERANCE:
        return rec2, rebuilt, True
    return rec, same, False


# --- a whole export -------------------------------------------------------------------------


def resimulate(samples: pd.DataFrame, trials: pd.DataFrame, config: dict[str, Any], *, keep_records: bool = False) -> list[TrialCheck]:
    """Every trial of trials.csv that has rows, in its order."""
    rows = samples[samples["phase"] == "trial"]
    groups = {k: g.sort_values("tick", kind="stable") for k, g in rows.groupby(["participant_id", "trial"], sort=False)}
    out = []
    for t in trials.itertuples(index=False):
        g = groups.get((t.participant_id, t.trial))
        if g is None or g.empty:
            continue
        out.append(resimulate_trial(g, t, config, keep_records=keep_records))
    return out


def summary(checks: list[TrialCheck]) -> dict[str, Any]:
    finite = [c.max_abs_dev for c in checks]
    return {
        "trials": len(checks),
        "mismatched": sum(not c.matches for c in checks),
        "max_abs_dev": float(max(finite, default=0.0)),
    }
