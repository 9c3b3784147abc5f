"""Synthetic exports for the analysis tests (and for timing ``hai analyze``).

Walks are generated directly, not by the model: to a pole the participant heads at an
angle ``bulge * d / d0`` off the pole direction (``d`` the remaining distance, ``d0`` the
first), so the path curves and straightens out and a_void grows with ``bulge``; to the
object it walks straight at the object while the robot comes closer (model robot) or
wanders (random walker).

Run as a script to write a 54-trial export with the paper's trial counts:
    python tests/experiments/exp_synth.py OUT_DIR
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from experiments.data.export import write_export  # noqa: E402
from experiments.data.schema import SAMPLE_COLUMNS  # noqa: E402
from model.condition import Condition  # noqa: E402

POLES = {0: (-7.0, -3.5), 1: (-7.0, 0.0), 2: (-7.0, 3.5), 3: (7.0, -3.5), 4: (7.0, 0.0), 5: (7.0, 3.5)}
STEP = 1.2 * 0.05  # participant metres per tick
ROBOT_STEP = 0.8 * 0.05
PAPER_TRIALS = {"psi=0.001": 11, "psi=0.005": 16, "psi=0.01": 14, "RW": 13}
#: base bulge (rad) and its change per movement index, per condition
BULGE = {"psi=0.001": (0.45, 0.02), "psi=0.005": (0.30, 0.0), "psi=0.01": (0.28, -0.01), "RW": (0.25, 0.0)}
CONFIG = {"field": {"width": 16.0, "height": 12.0}, "poles": {str(k): list(v) for k, v in POLES.items()}, "tick": 0.05}


class _Log:
    def __init__(self, pid: str, trial: int, condition: str, phase: str, wall0: float) -> None:
        self.pid, self.trial, self.condition, self.phase = pid, trial, condition, phase
        self.psi = np.nan if condition == "" else (Condition.parse(condition, label=True).psi or np.nan)
        self.tick = 0
        self.wall = wall0
        self.rows: list[dict] = []

    def add(self, task, target, txy, p, yaw, r, ryaw, events=(), robot_present=True) -> None:
        model = self.condition.startswith("psi=")
        self.rows.append(
            {
                "participant_id": self.pid, "trial": self.trial, "condition": self.condition, "psi": self.psi,
                "phase": self.phase, "task": task, "target": target, "target_x": txy[0], "target_y": txy[1],
                "tick": self.tick, "t": self.tick * 0.05, "wall_time": self.wall, "px": p[0], "py": p[1],
                "p_yaw": yaw, "p_face_yaw": yaw,
                "rx": r[0] if robot_present else np.nan, "ry": r[1] if robot_present else np.nan,
                "r_yaw": ryaw if robot_present else np.nan,
                "r_c": 0.5 if model else np.nan, "r_a": 0.5 if model else np.nan,
                "est_c": -0.2 if model else np.nan, "est_a": -0.2 if model else np.nan,
                "keys": "W", "event": ";".join(events),
            }
        )  # fmt: skip
        self.tick += 1
        self.wall += 0.05


def _pole_walk(log: _Log, task: int, k: int, p: np.ndarray, bulge: float, rng: np.random.Generator, pause_at: int | None) -> np.ndarray:
    goal = np.array(POLES[k])
    d0 = float(np.linalg.norm(goal - p))
    side = rng.choice([-1.0, 1.0])
    r, ryaw = np.zeros(2), 0.0
    n = 0
    events = ["task_start"]
    while True:
        u = goal - p
        d = float(np.linalg.norm(u))
        if d <= 0.6:
            log.add(task, f"pole:{k}", goal, p, 0.0, r, ryaw, events + ["reached"])
            return p
        log.add(task, f"pole:{k}", goal, p, 0.0, r, ryaw, events)
        events = []
        if pause_at is not None and n == pause_at:
            log.rows[-1]["event"] = ";".join(filter(None, [log.rows[-1]["event"], "paused"]))
            log.wall += 30.0
            events = ["resumed"]
        ang = np.arctan2(u[1], u[0]) + side * bulge * min(d / d0, 1.0) + rng.normal(0, 0.02)
        p = p + min(STEP, d - 0.59) * np.array([np.cos(ang), np.sin(ang)])
        n += 1


def _object_walk(log: _Log, task: int, p: np.ndarray, rw: bool, rng: np.random.Generator) -> np.ndarray:
    r = np.zeros(2)
    ryaw = float(np.arctan2(p[1], p[0])) if not rw else float(rng.uniform(-np.pi, np.pi))
    events = ["task_start"]
    for _ in range(4000):
        obj = r + 0.3 * np.array([np.cos(ryaw), np.sin(ryaw)])
        u = obj - p
        d = float(np.linalg.norm(u))
        if d <= 1.0:
            log.add(task, "object", obj, p, 0.0, r, ryaw, events + ["reached"])
            return p
        log.add(task, "object", obj, p, 0.0, r, ryaw, events)
        events = []
        p = p + STEP * u / d
        if rw:  # wander away: a random heading process biased off the participant
            ryaw += rng.normal(0, 0.3)
            away = np.arctan2(r[1] - p[1], r[0] - p[0])
            ryaw = ryaw + 0.2 * np.sin(away - ryaw)
            step = 0.9 * ROBOT_STEP * np.array([np.cos(ryaw), np.sin(ryaw)])
            r = np.clip(r + step, [-5.0, -4.0], [5.0, 4.0])
        else:
            v = p - r
            if np.linalg.norm(v) > 1.2:
                r = r + ROBOT_STEP * v / np.linalg.norm(v)
            ryaw = float(np.arctan2(v[1], v[0]))
    raise RuntimeError("object walk did not finish")


def trial_rows(
    pid: str,
    trial: int,
    condition: str,
    seed: int,
    *,
    pause_task: int | None = None,
    bulge: tuple[float, float] | None = None,
    trial_sd: float = 0.06,
    task_sd: float = 0.1,
) -> list[dict]:
    """One 10-task trial (objects at tasks 3 and 7), optionally with a pause in one task.

    The bulge of the m-th walk is base + slope * m, plus Normal noise per trial and per task.
    """
    rng = np.random.default_rng(seed)
    base, slope = bulge or BULGE[condition]
    base = base + rng.normal(0, trial_sd)
    log = _Log(pid, trial, condition, "trial", 1.7e9 + 1000.0 * seed)
    p = np.array([-6.4, 0.0])
    side = +1
    for task in range(1, 11):
        pause_at = 5 if task == pause_task else None
        if task in (3, 7):
            p = _object_walk(log, task, p, condition == "RW", rng)
        else:
            k = int(rng.integers(3)) + (3 if side > 0 else 0)
            bulge_m = base + slope * task + rng.normal(0, task_sd)
            p = _pole_walk(log, task, k, p, max(bulge_m, 0.0), rng, pause_at)
            side = -side
    return log.rows


def familiarization_rows(pid: str, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    log = _Log(pid, 0, "", "familiarization", 1.6e9)
    p = np.array([-6.4, 0.0])
    for task, k in enumerate((4, 1), start=1):
        p = _pole_walk(log, task, k, p, 0.0, rng, None)
    for row in log.rows:
        for c in ("rx", "ry", "r_yaw", "r_c", "r_a", "est_c", "est_a"):
            row[c] = np.nan
    return log.rows


def make_export(
    out: Path,
    trials_per_condition: Mapping[str, int] | None = None,
    *,
    seed: int = 0,
    trials_per_participant: int = 3,
    pause_tasks: Sequence[tuple[int, int]] = ((0, 4),),
    familiarization: bool = True,
    overwrite: bool = False,
) -> Path:
    """Write a synthetic export; ``pause_tasks`` holds (trial index, task) pairs with a pause."""
    counts = dict(trials_per_condition or PAPER_TRIALS)
    conds = [c for c, n in counts.items() for _ in range(n)]
    rng = np.random.default_rng(seed)
    rng.shuffle(conds)
    rows: list[dict] = []
    trials: list[dict] = []
    pids: list[str] = []
    pauses = dict(pause_tasks)
    for i, cond in enumerate(conds):
        pid = f"P{i // trials_per_participant + 1:03d}"
        trial = i % trials_per_participant + 1
        if trial == 1:
            pids.append(pid)
            if familiarization:
                rows += familiarization_rows(pid, seed * 1000 + i)
        rows += trial_rows(pid, trial, cond, seed * 1000 + i + 1, pause_task=pauses.get(i))
        psi = Condition.parse(cond, label=True).psi
        trials.append(
            {
                "participant_id": pid, "trial": trial, "condition": cond, "psi": np.nan if psi is None else psi,
                "robot_c0": np.nan if psi is None else 0.5, "robot_a0": np.nan if psi is None else 0.5,
                "seed": seed * 1000 + i + 1, "status": "done", "started_at": "2025-01-01T10:00:00Z",
                "ended_at": "2025-01-01T10:05:00Z", "n_tasks_done": 10, "n_pauses": int(i in pauses),
                "n_focus_lost": 0, "missed_ticks": 0,
            }
        )  # fmt: skip
    samples = pd.DataFrame(rows, columns=list(SAMPLE_COLUMNS))
    participants = pd.DataFrame(
        {"participant_id": pids, "external_id": "", "age": 21.0, "gender": "", "note": "synthetic", "created_at": "2025-01-01T09:00:00Z"}
    )
    return write_export(
        out,
        samples=samples,
        trials=pd.DataFrame(trials),
        participants=participants,
        meta={"config": CONFIG, "source": "tests/experiments/exp_synth.py"},
        overwrite=overwrite,
    )


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tests/experiments/exp_synth.py OUT_DIR")
    print(make_export(Path(sys.argv[1]), overwrite=True))
