"""Whole simulated experiments: the paper's protocol run headless, written as a SPEC §5 export.

One simulated participant per trial, drawn from a population (SPEC §3.5); the same target
rules, 50 ms tick, phase engine and export writer as the server.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from experiments.export import write_export
from experiments.records import sample_row
from experiments.schema import PARTICIPANT_COLUMNS, TICK_SECONDS, TRIAL_COLUMNS, condition_label
from model.agents import SimulatedParticipant
from model.geometry import Pose
from model.params import FieldConfig, ModelRobotConfig, PopulationConfig, RandomWalkerConfig
from model.protocol import trial_targets
from model.simulation import draw_participant, make_robot, run_phase
from model.trial import PhaseRun

PAPER_CONDITIONS: tuple[float | None, ...] = (0.001, 0.005, 0.01, None)  # None: the random walker
PAPER_COUNTS: tuple[int, ...] = (11, 16, 14, 13)
# Simulated time starts at a fixed instant so the same seed writes the same files.
EPOCH = 1_767_225_600.0  # 2026-01-01T00:00:00Z


def robot_config(psi: float | None) -> ModelRobotConfig | RandomWalkerConfig:
    return RandomWalkerConfig() if psi is None else ModelRobotConfig(psi=psi)


def simulate_experiment(
    out_dir: str | Path,
    *,
    trials_per_condition: Sequence[int] = PAPER_COUNTS,
    conditions: Sequence[float | None] = PAPER_CONDITIONS,
    seed: int = 1,
    population: PopulationConfig = PopulationConfig(),
    field: FieldConfig = FieldConfig(),
    progress: bool = True,
    overwrite: bool = False,
) -> Path:
    if len(trials_per_condition) != len(conditions):
        raise ValueError(f"{len(trials_per_condition)} counts given for {len(conditions)} conditions")
    if any(n < 0 for n in trials_per_condition):
        raise ValueError("trial counts must be >= 0")
    plan = [psi for psi, n in zip(conditions, trials_per_condition) for _ in range(n)]
    if not plan:
        raise ValueError("nothing to simulate: every trial count is 0")
    children = np.random.SeedSequence(seed).spawn(len(plan))
    samples: list[dict[str, Any]] = []
    trials: list[dict[str, Any]] = []
    participants: list[dict[str, Any]] = []
    clock = EPOCH
    for i, (psi, child) in enumerate(tqdm(list(zip(plan, children)), desc="simulated trials", disable=not progress)):
        rng = np.random.default_rng(child)
        pid = f"sim-{i + 1:03d}"
        cond = robot_config(psi)
        trial_seed = int(child.generate_state(1)[0])
        person = SimulatedParticipant(draw_participant(population, rng), Pose(*field.start), rng)
        robot = make_robot(cond, field, rng)
        result = run_phase(PhaseRun(trial_targets(trial_seed, field), field, robot, person.pose), person)
        label = condition_label(psi)
        for rec in result.records:
            samples.append(
                sample_row(rec, participant_id=pid, trial=1, condition=label, psi=psi, phase="trial",
                           wall_time=clock + rec.tick * TICK_SECONDS)
            )  # fmt: skip
        n_ticks = len(result.records)
        initial = cond.initial if isinstance(cond, ModelRobotConfig) else None
        trials.append(
            dict(zip(TRIAL_COLUMNS, [
                pid, 1, label, psi, initial.c if initial else None, initial.a if initial else None, trial_seed,
                "done", _iso(clock), _iso(clock + n_ticks * TICK_SECONDS),
                sum("reached" in r.events for r in result.records), 0, 0, 0,
            ]))  # fmt: skip
        )
        participants.append(dict(zip(PARTICIPANT_COLUMNS, [pid, "", None, "", "simulated", _iso(clock)])))
        clock += n_ticks * TICK_SECONDS + 60.0
    meta = {
        "config": {
            "source": "simulation",
            "seed": seed,
            "trials_per_condition": dict(zip([condition_label(p) for p in conditions], trials_per_condition)),
            "field": field.model_dump(mode="json"),
            "robot": {condition_label(p): robot_config(p).model_dump(mode="json") for p in conditions},
            "population": population.model_dump(mode="json"),
        }
    }
    return write_export(
        out_dir,
        samples=pd.DataFrame(samples),
        trials=pd.DataFrame(trials, columns=list(TRIAL_COLUMNS)),
        participants=pd.DataFrame(participants, columns=list(PARTICIPANT_COLUMNS)),
        meta=meta,
        overwrite=overwrite,
    )


def _iso(unix: float) -> str:
    return datetime.fromtimestamp(round(unix, 3), tz=timezone.utc).isoformat(timespec="milliseconds")
