"""The simulated participant's perception checked against the truth (docs/MODEL.md, "Perception").

`perception_check` runs simulated trials (drawn participants, every paper condition) with
the participant recording each observation it fed its h: its own pose, the robot's true
poses and the poses it saw. Two estimators with the participant's settings then read the
same ticks, one from the seen poses and one from the true ones:

* `accept_corr`: within the onset distance (3.6 m), the correlation of the participant's
  estimate of the robot's acceptance with the estimate from the true poses;
* `speed_error_sd`: the SD of the seen speed minus the true speed (m/s).

`visibility_effect` runs the same participants and trials with the 90 deg field of view and
without it and reports the per-trial measures (a_void, movement) and the share of ticks
the robot was in view; `visibility_summary` pairs the two views per seed
(`hai bench perception --visibility`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from experiments.simulation.design import PAPER_CONDITIONS
from experiments.simulation.simulate import robot_config
from model.agents import SimulatedParticipant
from model.condition import Condition
from model.estimation import Estimator
from model.geometry import Pose
from model.params import DT, FieldConfig, ParticipantConfig, PerceptionConfig, PopulationConfig
from model.protocol import robot_seed, trial_targets
from model.robots import make_robot
from model.simulation import draw_participant, run_phase
from model.trial import PhaseRun

FIELD = FieldConfig()


def _trial(person: ParticipantConfig, label: str, seed: int, trial: int, record: bool) -> tuple[SimulatedParticipant, Any]:
    rng = np.random.default_rng(np.random.SeedSequence([seed, trial, 7]))
    participant = SimulatedParticipant(person, Pose(*FIELD.start), rng)
    if record:
        participant.observations = []
        participant.views = []
    robot = make_robot(robot_config(label), FIELD, np.random.default_rng(robot_seed(seed, trial)))
    result = run_phase(PhaseRun(trial_targets(seed * 100 + trial, FIELD), FIELD, robot, participant.pose), participant)
    return participant, result


def _people(seed: int, n: int, locomotion: str, perception: PerceptionConfig | None = None) -> list[ParticipantConfig]:
    ss = np.random.SeedSequence([seed, 26]).spawn(n)
    people = [draw_participant(PopulationConfig(), np.random.default_rng(s), locomotion) for s in ss]  # type: ignore[arg-type]
    return people if perception is None else [p.model_copy(update={"perception": perception}) for p in people]


def perception_check(
    seeds: Sequence[int] = (1, 2, 3),
    conditions: Sequence[str] = PAPER_CONDITIONS,
    locomotion: str = "keyboard",
    onset: float = 3.6,
    perception: PerceptionConfig | None = None,
) -> dict[str, Any]:
    """Per seed and pooled: accept_corr, speed_error_sd (and within the onset distance), ticks.
    `perception` replaces the participants' own (to show what each source of error does)."""
    per_seed = []
    pooled: dict[str, list[np.ndarray]] = {"a_seen": [], "a_true": [], "near": [], "dv": []}
    for seed in seeds:
        people = _people(seed, len(conditions), locomotion, perception)
        acc: dict[str, list[np.ndarray]] = {k: [] for k in pooled}
        for k, (label, person) in enumerate(zip(conditions, people), start=1):
            participant, _ = _trial(person, label, seed, k, record=True)
            for key, v in _read(participant, person).items():
                acc[key].append(v)
        arrays = {key: np.concatenate(v) if v else np.zeros(0) for key, v in acc.items()}
        for key in pooled:
            pooled[key].append(arrays[key])
        per_seed.append({"seed": seed, **_measures(arrays, onset)})
    all_arrays = {key: np.concatenate(v) for key, v in pooled.items()}
    corr = [p["accept_corr"] for p in per_seed]
    sd = [p["speed_error_sd"] for p in per_seed]
    return {
        "seeds": list(seeds),
        "locomotion": locomotion,
        "conditions": list(conditions),
        **_measures(all_arrays, onset),
        "accept_corr_min_seed": min(corr),
        "speed_error_sd_max_seed": max(sd),
        "per_seed": per_seed,
    }


def _read(participant: SimulatedParticipant, person: ParticipantConfig) -> dict[str, np.ndarray]:
    seen_h, true_h = Estimator(person.estimator, person.observed), Estimator(person.estimator, person.observed)
    obs = participant.observations or []
    a_seen, a_true, near, dv = (np.empty(len(obs)) for _ in range(4))
    for i, (me, before, after, s_before, s_after) in enumerate(obs):
        a_seen[i] = seen_h.update(me, s_before, s_after)[1]
        a_true[i] = true_h.update(me, before, after)[1]
        near[i] = math.hypot(after.x - me.x, after.y - me.y)
        v_true = math.hypot(after.x - before.x, after.y - before.y) / DT
        v_seen = math.hypot(s_after.x - s_before.x, s_after.y - s_before.y) / DT
        dv[i] = v_seen - v_true
    return {"a_seen": a_seen, "a_true": a_true, "near": near, "dv": dv}


def _measures(a: dict[str, np.ndarray], onset: float) -> dict[str, float]:
    near = a["near"] <= onset
    x, y = a["a_seen"][near], a["a_true"][near]
    corr = float(np.corrcoef(x, y)[0, 1]) if x.size > 2 and x.std() > 0 and y.std() > 0 else math.nan
    return {
        "ticks": int(a["near"].size),
        "ticks_within_onset": int(near.sum()),
        "accept_corr": round(corr, 4),
        "speed_error_sd": round(float(a["dv"].std()), 4) if a["dv"].size else math.nan,
        "speed_error_sd_within_onset": round(float(a["dv"][near].std()), 4) if near.any() else math.nan,
        "accept_saturated_seen": round(float(np.mean(np.abs(x) >= 0.99)), 4) if x.size else math.nan,
        "accept_saturated_true": round(float(np.mean(np.abs(y) >= 0.99)), 4) if y.size else math.nan,
    }


def visibility_effect(
    seeds: Sequence[int] = (1, 2, 3), conditions: Sequence[str] = PAPER_CONDITIONS, locomotion: str = "keyboard"
) -> pd.DataFrame:
    """One row per seed x condition x view (fov90 / all-seeing): a_void, movement, share in view."""
    from experiments.data.measures import per_trial
    from experiments.data.records import sample_row
    from experiments.data.schema import SAMPLE_COLUMNS
    from experiments.data.tasks import build_tasks

    rows = []
    for seed in seeds:
        people = _people(seed, len(conditions), locomotion)
        for view, fov in (("fov90", 90.0), ("all", None)):
            samples = []
            in_view = {}
            for k, (label, person) in enumerate(zip(conditions, people), start=1):
                p = person.model_copy(update={"perception": PerceptionConfig(field_of_view_deg=fov)})
                participant, result = _trial(p, label, seed, k, record=False)
                pid = f"sim-{k:03d}"
                samples.append(pd.DataFrame([
                    sample_row(r, participant_id=pid, trial=1, condition=label, psi=Condition.parse(label, label=True).psi, phase="trial", wall_time=0.0, keys=key)
                    for r, key in zip(result.records, result.keys)
                ], columns=list(SAMPLE_COLUMNS)))  # fmt: skip
                in_view[label] = _share_in_view(result.records, participant.cfg.perception)
            tasks = build_tasks(pd.concat(samples, ignore_index=True))
            tasks = tasks[(tasks["phase"] == "trial") & (tasks["reached"] == 1)]
            for _, t in per_trial(tasks).iterrows():
                rows.append({"seed": seed, "view": view, "condition": t["condition"], "a_void": t["a_void"],
                             "movement": t["movement"], "in_view": in_view[t["condition"]]})  # fmt: skip
    return pd.DataFrame(rows)


def _share_in_view(records: list[Any], perception: PerceptionConfig) -> float:
    fov = perception.field_of_view_deg
    if fov is None:
        return 1.0
    seen = [
        abs(math.remainder(math.atan2(r.robot.y - r.participant.y, r.robot.x - r.participant.x) - r.participant.yaw, math.tau))
        <= math.radians(fov) / 2
        for r in records
        if r.robot is not None
    ]
    return float(np.mean(seen)) if seen else math.nan


def seed_interval(values: Sequence[float]) -> dict[str, float]:
    """Mean over seeds with a t 95 % interval (seeds are independent; ticks are not)."""
    import scipy.stats

    v = np.array([x for x in values if not math.isnan(x)])
    if v.size < 2:
        return {"mean": float(v.mean()) if v.size else math.nan, "low": math.nan, "high": math.nan, "min": math.nan, "max": math.nan}
    half = float(scipy.stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    return {
        "mean": round(float(v.mean()), 4),
        "low": round(float(v.mean()) - half, 4),
        "high": round(float(v.mean()) + half, 4),
        "min": round(float(v.min()), 4),
        "max": round(float(v.max()), 4),
    }


def visibility_summary(df: pd.DataFrame) -> dict[str, Any]:
    """Per condition: a_void, movement and the share in view under each view, and the 90 deg
    view minus the all-seeing one, paired by seed (the same people and trials), each the mean
    over seeds with its 95 % interval."""
    out: dict[str, Any] = {"seeds": sorted(int(s) for s in df["seed"].unique()), "conditions": {}}
    for cond, g in df.groupby("condition", sort=False):
        wide = g.pivot_table(index="seed", columns="view", values=["a_void", "movement", "in_view"])
        row: dict[str, Any] = {}
        for m in ("a_void", "movement", "in_view"):
            row[m] = {view: seed_interval(wide[(m, view)].tolist()) for view in ("fov90", "all")}
        for m in ("a_void", "movement"):
            row[f"{m}_fov90_minus_all"] = seed_interval((wide[(m, "fov90")] - wide[(m, "all")]).tolist())
        out["conditions"][str(cond)] = row
    return out
