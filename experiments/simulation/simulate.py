"""Whole simulated experiments: the paper's design run headless, written as an export (docs/DATA.md).

Participants are drawn once from a population and keep their parameters across their
trials (experiments/simulation/design.py says who does which); the same target rules, 50 ms tick,
phase engine and export writer as the server.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from experiments.data.export import write_export
from experiments.data.records import sample_row
from experiments.data.schema import PARTICIPANT_COLUMNS, SAMPLE_COLUMNS, TICK_SECONDS, TRIAL_COLUMNS, iso_time
from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS, assign
from model.agents import SimulatedParticipant
from model.condition import Condition
from model.geometry import Pose
from model.params import EstimatorConfig, FieldConfig, Locomotion, ParticipantConfig, PopulationConfig, Spread
from model.protocol import robot_seed, trial_targets
from model.robots import RobotConfig, make_robot
from model.robots.model_robot import KIND as MODEL_ROBOT
from model.simulation import draw_participant, run_phase
from model.trial import PhaseRun

__all__ = ["PAPER_CONDITIONS", "PAPER_COUNTS", "NULL_POPULATION", "POPULATIONS", "robot_config", "simulate_experiment"]

# Simulated time starts at a fixed instant so the same seed writes the same files.
EPOCH = 1_767_225_600.0  # 2026-01-01T00:00:00Z

#: H2's null: participants that neither adapt nor learn (psi_P = 0), their state fixed
#: near rejection, otherwise the default population.
NULL_POPULATION = PopulationConfig(
    psi=Spread(mean=0.0), c0=Spread(mean=-0.8, sd=0.05, low=-0.9, high=-0.6), a0=Spread(mean=-0.8, sd=0.05, low=-0.9, high=-0.6)
)
POPULATIONS = {"default": PopulationConfig(), "null": NULL_POPULATION}

# trials.csv of a simulation: the core columns and the task counts. The page's telemetry
# (fps, window, ...) is the browser's and has no simulated counterpart: left out, as
# optional extras may be (experiments/data/schema.py).
SIM_TRIAL_COLUMNS = (*TRIAL_COLUMNS, "n_reached", "n_skipped", "n_interrupted")


def robot_config(condition: str | Condition, options: dict[str, Any] | None = None) -> RobotConfig:
    """The robot of a condition (a label or a Condition). `options`: the other fields of
    every model robot (a simulation's `robot` settings); the other kinds take their defaults."""
    cond = _condition(condition)
    return cond.robot.configure(cond, (options or {}) if cond.robot is MODEL_ROBOT else {})


def _condition(condition: str | Condition) -> Condition:
    return condition if isinstance(condition, Condition) else Condition.parse(condition, label=True)


def simulate_experiment(
    out_dir: str | Path,
    *,
    trials_per_condition: Sequence[int] = PAPER_COUNTS,
    conditions: Sequence[str | Condition] = PAPER_CONDITIONS,
    participants: int | None = None,
    seed: int = 1,
    population: PopulationConfig = PopulationConfig(),
    field: FieldConfig = FieldConfig(),
    robot: dict[str, Any] | None = None,  # settings for every model robot, e.g. {"g_rate_hz": 90.0}
    progress: bool = True,
    overwrite: bool = False,
    workers: int | None = None,
    locomotion: Locomotion = "keyboard",
    learning_rate: float = 0.0,
) -> Path:
    """Simulate the design and write the export to `out_dir`; see experiments/simulation/design.py.

    `locomotion`: keyboard (the browser lab: no gait sway) or treadmill (each participant's
    stride sway); `learning_rate`: the participants' delta-rule learning (docs/MODEL.md)."""
    sim = simulate_frames(
        trials_per_condition=trials_per_condition, conditions=conditions, participants=participants, seed=seed,
        population=population, field=field, robot=robot, progress=progress, workers=workers,
        locomotion=locomotion, learning_rate=learning_rate,
    )  # fmt: skip
    return write_export(out_dir, **sim, overwrite=overwrite)


def simulate_frames(
    *,
    trials_per_condition: Sequence[int] = PAPER_COUNTS,
    conditions: Sequence[str | Condition] = PAPER_CONDITIONS,
    participants: int | None = None,
    seed: int = 1,
    population: PopulationConfig = PopulationConfig(),
    field: FieldConfig = FieldConfig(),
    robot: dict[str, Any] | None = None,
    progress: bool = False,
    workers: int | None = 1,
    locomotion: Locomotion = "keyboard",
    learning_rate: float = 0.0,
) -> dict[str, Any]:
    """The export's tables in memory (samples, trials, participants, meta): what a sweep needs."""
    labels = [_condition(c).label for c in conditions]
    design = assign(list(trials_per_condition), labels, participants, seed)
    people = np.random.SeedSequence(seed).spawn(len(design))
    jobs = []
    for a, ss in zip(design, people):
        draw_ss, *trial_ss = ss.spawn(1 + len(a.conditions))
        person = draw_participant(population, np.random.default_rng(draw_ss), locomotion, learning_rate)
        for t, (cond, tss) in enumerate(zip(a.conditions, trial_ss), start=1):
            jobs.append((a.index, t, cond, tss, person, field, robot))
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    # Trials are seeded one by one, so running them in parallel keeps the output
    # identical to a serial run.
    with ProcessPoolExecutor(workers) if workers > 1 else _Serial() as pool:
        done = list(tqdm(pool.map(_one_trial, jobs), total=len(jobs), desc="simulated trials", disable=not progress))
    samples, trials, participants_rows = [], [], {}
    clock = EPOCH
    for trial_samples, trial_row, n_ticks in done:
        pid = trial_row["participant_id"]
        trial_samples["wall_time"] = clock + trial_samples["t"]
        samples.append(trial_samples)
        trial_row["started_at"], trial_row["ended_at"] = iso_time(clock), iso_time(clock + n_ticks * TICK_SECONDS)
        trials.append(trial_row)
        participants_rows.setdefault(pid, dict(zip(PARTICIPANT_COLUMNS, [pid, "", None, "", "simulated", iso_time(clock)])))
        clock += n_ticks * TICK_SECONDS + 60.0
    meta = {
        "config": {
            "source": "simulation",
            "seed": seed,
            "trials_per_condition": dict(zip(labels, trials_per_condition)),
            "participants": len(design),
            "design": {f"sim-{a.index + 1:03d}": list(a.conditions) for a in design},
            "field": field.model_dump(mode="json"),
            "robot": {c: _condition(c).robot.dump(robot_config(c, robot)) for c in labels},
            "population": population.model_dump(mode="json"),
            "locomotion": locomotion,
            "learning_rate": learning_rate,
        }
    }
    return {
        "samples": pd.concat(samples, ignore_index=True),
        "trials": pd.DataFrame(trials, columns=list(SIM_TRIAL_COLUMNS)),
        "participants": pd.DataFrame(list(participants_rows.values()), columns=list(PARTICIPANT_COLUMNS)),
        "meta": meta,
    }


Job = tuple[int, int, str, np.random.SeedSequence, ParticipantConfig, FieldConfig, "dict[str, Any] | None"]


def _one_trial(job: Job) -> tuple[pd.DataFrame, dict[str, Any], int]:
    """One trial of one simulated participant; wall times are filled in by the caller."""
    index, trial, label, child, person, field, options = job
    rng = np.random.default_rng(child)
    pid = f"sim-{index + 1:03d}"
    condition = Condition.parse(label, label=True)
    cond = robot_config(condition, options)
    trial_seed = int(child.generate_state(1)[0])
    participant = SimulatedParticipant(person, Pose(*field.start), rng)
    # The robot's own draws, from the recorded seed (as the server's): the log then
    # reproduces the robot without the participant's draws (`hai resimulate`).
    robot = make_robot(cond, field, np.random.default_rng(robot_seed(trial_seed, trial)))
    result = run_phase(PhaseRun(trial_targets(trial_seed, field), field, robot, participant.pose), participant)
    psi = condition.psi
    rows = [
        sample_row(r, participant_id=pid, trial=trial, condition=label, psi=psi, phase="trial", wall_time=0.0, keys=k, face_yaw=v)
        for r, k, v in zip(result.records, result.keys, result.views)
    ]  # p_face_yaw: where it looked (the page's mouse-look), as the server logs the page's view
    initial = condition.robot.initial(cond)
    reached = sum("reached" in r.events for r in result.records)
    trial_row = dict(zip(SIM_TRIAL_COLUMNS, [
        pid, trial, label, psi, initial[0] if initial else None, initial[1] if initial else None, trial_seed,
        "done", "", "", reached, 0, 0, 0, reached, 0, 0,  # a simulated participant is never skipped nor paused
    ]))  # fmt: skip
    return pd.DataFrame(rows, columns=list(SAMPLE_COLUMNS)), trial_row, len(result.records)


def drawn_participants(
    *,
    trials_per_condition: Sequence[int] = PAPER_COUNTS,
    conditions: Sequence[str | Condition] = PAPER_CONDITIONS,
    participants: int | None = None,
    seed: int = 1,
    population: PopulationConfig = PopulationConfig(),
    locomotion: Locomotion = "keyboard",
    learning_rate: float = 0.0,
) -> dict[str, ParticipantConfig]:
    """The true parameters of each simulated participant of `simulate_frames` with the
    same arguments (the recovery study of experiments/fitting/fit.py compares fits with them)."""
    labels = [_condition(c).label for c in conditions]
    design = assign(list(trials_per_condition), labels, participants, seed)
    people = np.random.SeedSequence(seed).spawn(len(design))
    out = {}
    for a, ss in zip(design, people):
        draw_ss = ss.spawn(1 + len(a.conditions))[0]
        out[f"sim-{a.index + 1:03d}"] = draw_participant(population, np.random.default_rng(draw_ss), locomotion, learning_rate)
    return out


class _Serial:
    """A stand-in for a process pool with one worker: no processes to start."""

    def __enter__(self) -> _Serial:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def map(self, fn, jobs):  # type: ignore[no-untyped-def]
        return map(fn, jobs)


def estimator_options(method: str) -> dict[str, Any]:
    """Robot options selecting h's variant by name ("held", "window" or "one-step")."""
    if method not in ("held", "window", "one-step"):
        raise ValueError(f"--estimator must be held, window or one-step, got {method!r}")
    return {"estimator": EstimatorConfig(method=method)}  # type: ignore[arg-type]
