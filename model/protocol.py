"""The protocol's target rules (paper §3.2, docs/PROTOCOL.md): pure logic, one implementation.

A trial has 10 tasks: 8 pole targets and 2 object targets in random order, the object
never twice in a row; each pole is drawn from the poles on the side opposite the
previous pole (the first one opposite the start side). Targets are returned as the
export's labels (`pole:K`, `object`: model/tasks/).
"""

from __future__ import annotations

import numpy as np

from model.condition import Condition
from model.params import FieldConfig
from model.tasks import OBJECT, POLE

#: The paper's four conditions, in its order: model robots with psi 0.001, 0.005 and 0.01, and the random walker.
PAPER_CONDITIONS: tuple[Condition, ...] = tuple(Condition.parse(s, label=True) for s in ("psi=0.001", "psi=0.005", "psi=0.01", "RW"))
#: Tasks of one trial, and how many of them are object targets.
TRIAL_TASKS = 10
TRIAL_OBJECTS = 2

# Balanced rotation of the four paper conditions (docs/PROTOCOL.md). Rows of a Williams Latin
# square over A=psi 0.001, B=psi 0.005, C=psi 0.01, D=RW:
#   A B D C / B C A D / C D B A / D A C B
# Over every 4 participants each condition is in each of positions 1-3 once and left
# out once; in the full rows every ordered pair of neighbours occurs exactly once.
# Participant k (the k-th one created with the rotation) gets the first three of row k mod 4.
# The server (app/flow/plan.py) and the simulated design (experiments/simulation/design.py) share it.
ROTATION: tuple[tuple[int, int, int, int], ...] = ((0, 1, 3, 2), (1, 2, 0, 3), (2, 3, 1, 0), (3, 0, 2, 1))


def _start_side(field: FieldConfig) -> int:
    return -1 if field.start[0] < 0 else 1


def _object_slots(rng: np.random.Generator, n_tasks: int, n_objects: int) -> set[int]:
    # Choose object positions among n_tasks with no two adjacent: pick n_objects slots
    # among the n_tasks - n_objects + 1 "gaps" of the pole sequence (stars and bars).
    gaps = np.sort(rng.choice(n_tasks - n_objects + 1, size=n_objects, replace=False))
    return {int(g) + i for i, g in enumerate(gaps)}


def _poles(rng: np.random.Generator, n: int, field: FieldConfig) -> list[str]:
    side = _start_side(field)
    out = []
    for _ in range(n):
        side = -side
        choices = sorted(k for k in field.poles if field.side(k) == side)
        out.append(POLE.target(int(rng.choice(choices))).label)
    return out


def trial_targets(seed: int, field: FieldConfig = FieldConfig(), n_tasks: int = TRIAL_TASKS, n_objects: int = TRIAL_OBJECTS) -> list[str]:
    """The 10 targets of one trial, reproducible from `seed`."""
    if not 0 <= n_objects <= (n_tasks + 1) // 2:
        raise ValueError(f"{n_objects} objects cannot be placed among {n_tasks} tasks without two in a row")
    rng = np.random.default_rng(seed)
    slots = _object_slots(rng, n_tasks, n_objects)
    poles = iter(_poles(rng, n_tasks - n_objects, field))
    obj = OBJECT.target().label
    return [obj if i in slots else next(poles) for i in range(n_tasks)]


def walk_targets(seed: int, n: int, field: FieldConfig = FieldConfig()) -> list[str]:
    """Familiarization and practice: walks between poles, alternating sides."""
    if n < 0:
        raise ValueError("the number of walks must be >= 0")
    return _poles(np.random.default_rng(seed), n, field)


#: The phase code of a trial in the seed derivation (familiarization 1, practice 2, trial 3).
TRIAL_PHASE_CODE = 3


def robot_seed(trial_seed: int, trial: int, restarts: int = 0) -> int:
    """The seed of a trial's robot draws (the random walker's), from the trial's seed.

    The server and the simulation both seed the robot this way, so that a logged trial
    can be re-run from its recorded seed alone. `restarts`: how many times the trial was
    resumed before the robot was rebuilt (a server restart rebuilds it with fresh draws,
    so that a continued trial does not repeat the draws it already made).
    """
    ss = np.random.SeedSequence(entropy=trial_seed, spawn_key=(TRIAL_PHASE_CODE, trial, 1 + restarts))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))
