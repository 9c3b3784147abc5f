"""Which part of the simulated participant's perception costs its estimate of the robot what
(docs/MODEL.md, "Perception"; `hai bench perception --sources`).

The trials are simulated once with the participant's own perception (closed loop), recording
what its perception was given at every tick (`SimulatedParticipant.views`). Each variant of
the perception is then replayed on those ticks, open loop: the same paths, robots, view
directions and random stream, so variants differ only in what is seen (closed-loop variants
would also walk other paths, and a comparison of two runs would measure those paths). The
replay of the participant's own perception gives back exactly what it saw in the trial.

Per variant, on the ticks the participant saw the robot within the onset distance, its
estimate of the robot's acceptance is correlated with two references:

* ``true``: h on the true poses, the robot's move over the last tick: the issue's target;
* ``smoothed``: h on the true poses with the motion averaged over the participant's visual
  integration time: an observer without errors that sees motion as the motion system does.

``state_corr``: the participant's control state (its g, with its own psi, baseline and pull,
relaxing while it does not see the robot), driven by the variant's estimate and by the true
one, correlated over every pole-task tick within the onset distance, seen or not: what its
behaviour follows. Per condition: the correlation and the true estimate's SD (a condition
whose true estimate barely varies cannot correlate, whatever the perception).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from experiments.simulation.design import PAPER_CONDITIONS
from experiments.simulation.perception import _people, _trial, seed_interval
from model.estimation import Estimator
from model.params import DT, ParticipantConfig, PerceptionConfig
from model.perception import Perception
from model.update import consider_bounded

View = Any  # (me, view yaw, robot before, robot after, object task), or None at a task start

#: What each variant changes in the participant's PerceptionConfig. The literature's parts
#: (docs/MODEL.md): distance, direction and facing errors (slow), the Weber error of the seen
#: motion, its integration over 100 ms, the 90 deg field of view.
VARIANTS: dict[str, dict[str, Any]] = {
    "literature": {},
    "integration only": {"distance_weber": 0.0, "direction_sd_deg": 0.0, "heading_sd_deg": 0.0, "speed_weber": 0.0},
    "one-tick motion": {"integration_s": DT},
    "no Weber error": {"speed_weber": 0.0},
    "facing exact": {"heading_sd_deg": 0.0},
    "place exact": {"distance_weber": 0.0, "direction_sd_deg": 0.0},
    "pose errors only": {"speed_weber": 0.0, "integration_s": DT},
    "all-seeing": {"field_of_view_deg": None},
    # The judgment calls among the constants, halved and doubled (docs/MODEL.md's table).
    "fixation 0.15 s": {"pose_tau": 0.15},
    "fixation 0.6 s": {"pose_tau": 0.6},
    "direction 0.5 deg": {"direction_sd_deg": 0.5},
    "direction 2 deg": {"direction_sd_deg": 2.0},
    "distance 2.5 %": {"distance_weber": 0.025},
    "distance 10 %": {"distance_weber": 0.10},
    "integration 200 ms": {"integration_s": 0.2},
}
REFERENCE = "integration only"


def _rng(seed: int, trial: int) -> np.random.Generator:
    # The trial's own stream (experiments/simulation/perception.py `_trial`): the perception is its only user.
    return np.random.default_rng(np.random.SeedSequence([seed, trial, 7]))


def replay(
    views: Sequence[View],
    person: ParticipantConfig,
    perception: PerceptionConfig,
    rng: np.random.Generator,
    truth: Mapping[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """The ticks of `views` seen with `perception`: per tick with a robot, whether it was seen,
    the estimate of the robot's acceptance from what was seen and from the true poses (both h
    updated on the seen ticks only, as the participant's), the control state each drives,
    the distance, whether it is a pole task, and the seen speed's error. `truth`: the true
    estimate of an earlier replay with the same field of view (the same ticks are seen), reused."""
    cfg = person.model_copy(update={"perception": perception})
    perc = Perception(cfg, rng)
    seen_h, true_h = Estimator(cfg.estimator, cfg.observed), Estimator(cfg.estimator, cfg.observed)
    pull = cfg.baseline_rate * DT
    base = (cfg.initial.c, cfg.initial.a)
    s_seen = s_true = base
    cols: dict[str, list[float]] = {k: [] for k in ("seen", "a_seen", "a_true", "c_seen", "c_true", "near", "pole", "dv")}
    k = 0
    for v in views:
        if v is None:
            perc.new_task()
            continue
        me, view_yaw, before, after, object_task = v
        got = perc.see(view_yaw, me, before, after)
        dv = math.nan
        if got is not None:
            seen_h.update(me, *got)
            if truth is None:
                true_h.update(me, before, after)
            dv = (math.hypot(got[1].x - got[0].x, got[1].y - got[0].y) - math.hypot(after.x - before.x, after.y - before.y)) / DT
        a_true = true_h.est[1] if truth is None else float(truth["a_true"][k])
        if not object_task and cfg.psi != 0.0 and (got is not None or perc.unseen_s > 0.0):
            psi = cfg.psi if got is not None else 0.0  # unseen: nothing to consider, it relaxes
            s_seen = consider_bounded(s_seen, seen_h.est, psi, base, pull)
            if truth is None:
                s_true = consider_bounded(s_true, true_h.est, psi, base, pull)
        c_true = s_true[0] if truth is None else float(truth["c_true"][k])
        for key, val in (("seen", got is not None), ("a_seen", seen_h.est[1]), ("a_true", a_true), ("c_seen", s_seen[0]),
                         ("c_true", c_true), ("near", math.hypot(after.x - me.x, after.y - me.y)), ("pole", not object_task), ("dv", dv)):  # fmt: skip
            cols[key].append(float(val))
        k += 1
    out = {k: np.asarray(v) for k, v in cols.items()}
    out["seen"], out["pole"] = out["seen"].astype(bool), out["pole"].astype(bool)
    if truth is not None and not np.array_equal(out["seen"], truth["seen"]):
        raise ValueError("the reused true estimate was replayed on other seen ticks")
    return out


def _corr(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.corrcoef(x, y)[0, 1]) if x.size > 2 and x.std() > 0 and y.std() > 0 else math.nan


def _measures(r: Mapping[str, np.ndarray], onset: float) -> dict[str, float]:
    near = r["near"] <= onset
    seen = r["seen"] & near
    held = r["pole"] & near
    dv = r["dv"][r["seen"]]
    return {
        "accept_corr": round(_corr(r["a_seen"][seen], r["a_true"][seen]), 4),
        "accept_corr_smoothed": round(_corr(r["a_seen"][seen], r["a_ref"][seen]), 4) if "a_ref" in r else math.nan,
        "state_corr": round(_corr(r["c_seen"][held], r["c_true"][held]), 4),
        "true_sd": round(float(r["a_true"][seen].std()), 4) if seen.any() else math.nan,
        "seen_share": round(float(seen.sum() / max(1, near.sum())), 4),
        "speed_error_sd": round(float(dv.std()), 4) if dv.size else math.nan,
        "ticks_seen_within_onset": int(seen.sum()),
    }


def _cat(parts: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def perception_sources(
    seeds: Sequence[int] = (1, 2, 3, 4, 5),
    conditions: Sequence[str] = PAPER_CONDITIONS,
    locomotion: str = "keyboard",
    onset: float = 3.6,
    variants: Mapping[str, Mapping[str, Any]] = VARIANTS,
) -> dict[str, Any]:
    """Per variant: pooled measures, per seed, per condition, and the mean over seeds with its interval."""
    runs: dict[str, dict[str, list[dict[str, np.ndarray]]]] = {name: {} for name in variants}
    labels: list[str] = []
    for seed in seeds:
        people = _people(seed, len(conditions), locomotion)
        for k, (label, person) in enumerate(zip(conditions, people), start=1):
            participant, _ = _trial(person, label, seed, k, record=True)
            views = participant.views or []
            refs: dict[Any, dict[str, np.ndarray]] = {}
            for name, change in variants.items():
                perception = person.perception.model_copy(update=dict(change))
                fov = perception.field_of_view_deg
                if fov not in refs:
                    # The error-free observer with the participant's integration time: also the true estimate, once per view.
                    ref = person.perception.model_copy(update={**VARIANTS[REFERENCE], "field_of_view_deg": fov})
                    refs[fov] = replay(views, person, ref, _rng(seed, k))
                r = replay(views, person, perception, _rng(seed, k), truth=refs[fov])
                r["a_ref"] = refs[fov]["a_seen"]
                runs[name].setdefault(str(seed), []).append(r)
            labels.append(label)
    out: dict[str, Any] = {"seeds": list(seeds), "conditions": list(conditions), "locomotion": locomotion, "onset": onset,
                           "reference": REFERENCE, "variants": {}}  # fmt: skip
    for name, by_seed in runs.items():
        per_seed = {s: _measures(_cat(parts), onset) for s, parts in by_seed.items()}
        flat = [p for parts in by_seed.values() for p in parts]
        per_condition = {c: _measures(_cat([p for p, lab in zip(flat, labels) if lab == c]), onset) for c in conditions}
        out["variants"][name] = {
            "change": {k: v for k, v in variants[name].items()},
            **_measures(_cat(flat), onset),
            "over_seeds": {
                key: seed_interval([m[key] for m in per_seed.values()]) for key in ("accept_corr", "accept_corr_smoothed", "state_corr")
            },
            "per_seed": per_seed,
            "per_condition": per_condition,
        }
    return out


def sources_table(result: Mapping[str, Any]) -> str:
    """The result as a markdown table (docs/MODEL.md shows it as printed)."""
    conds = result["conditions"]
    lines = [
        "| perception | r vs true: pooled, mean over seeds [95 %] (min–max) | r vs smoothed | r of the state | "
        + " | ".join(f"r vs true, {c} (true SD)" for c in conds)
        + " | speed error SD |",
        "|---|---|---|---|" + "---|" * len(conds) + "---|",
    ]
    for name, v in result["variants"].items():
        o = v["over_seeds"]["accept_corr"]
        per = " | ".join(f"{v['per_condition'][c]['accept_corr']:.2f} ({v['per_condition'][c]['true_sd']:.2f})" for c in conds)
        lines.append(
            f"| {name} | {v['accept_corr']:.2f}, {o['mean']:.2f} [{o['low']:.2f}, {o['high']:.2f}] ({o['min']:.2f}–{o['max']:.2f}) | "
            f"{v['accept_corr_smoothed']:.2f} | {v['state_corr']:.2f} | {per} | {v['speed_error_sd']:.3f} m/s |"
        )
    return "\n".join(lines)
