"""The experiment's design: which simulated participant does which trials (paper §3.4).

The paper had 23 participants doing 1-3 trials each, 54 trials in all: 11 / 16 / 14 / 13 for
psi = 0.001 / 0.005 / 0.01 / RW. Which participant did how many is not reported; we
counterbalance as the server does: participant k takes its conditions from row k mod 4 of
the server's Williams rotation (model/protocol.py `ROTATION`), in that order, and does the
first n_k of them. The n_k (1-3) are drawn, reproducibly from the seed, among those that
give exactly the requested count per condition. Other condition lists rotate cyclically.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from model import protocol
from model.condition import Condition
from model.protocol import ROTATION

#: The paper's four conditions as condition strings ("psi=0.001", ..., "RW").
PAPER_CONDITIONS: tuple[str, ...] = tuple(c.label for c in protocol.PAPER_CONDITIONS)
PAPER_COUNTS: tuple[int, ...] = (11, 16, 14, 13)
PAPER_PARTICIPANTS = 23
MAX_TRIALS = 3  # per participant, as on the server


@dataclass(frozen=True)
class Assignment:
    """Participant `index` (0-based) does `conditions` as its trials 1, 2, ..."""

    index: int
    conditions: tuple[str, ...]


def rotation_rows(conditions: Sequence[str]) -> list[list[int]]:
    """Rows of condition indices: the server's rotation for the paper's four, else cyclic."""
    if tuple(conditions) == PAPER_CONDITIONS:
        return [list(r) for r in ROTATION]
    k = len(conditions)
    return [[(i + j) % k for j in range(k)] for i in range(k)]


def default_participants(counts: Sequence[int], conditions: Sequence[str]) -> int:
    """23 for the paper's design; else as few as can do the trials (one per trial for one condition)."""
    if tuple(conditions) == PAPER_CONDITIONS and tuple(counts) == PAPER_COUNTS:
        return PAPER_PARTICIPANTS
    per = min(MAX_TRIALS, len(conditions))
    return max(max(counts), -(-sum(counts) // per))


def assign(counts: Sequence[int], conditions: Sequence[str], n_participants: int | None = None, seed: int = 1) -> list[Assignment]:
    """Who does which trials; ValueError if the counts cannot be met with that many participants."""
    if len(counts) != len(conditions):
        raise ValueError(f"{len(counts)} counts given for {len(conditions)} conditions")
    if len(set(conditions)) != len(conditions):
        raise ValueError(f"a condition is listed twice: {', '.join(conditions)}")
    if any(n < 0 for n in counts):
        raise ValueError("trial counts must be >= 0")
    if sum(counts) == 0:
        raise ValueError("nothing to simulate: every trial count is 0")
    rows = rotation_rows(conditions)
    per = min(MAX_TRIALS, len(conditions))
    # Without a number given: the paper's 23, else the fewest participants that can do it.
    tries = [n_participants] if n_participants is not None else range(default_participants(counts, conditions), sum(counts) + 1)
    sizes = None
    for n in tries:
        if n < 1 or not n <= sum(counts) <= n * per:
            raise ValueError(f"{sum(counts)} trials cannot be shared by {n} participants doing 1-{per} trials each")
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
        sizes = _solve(list(counts), [rows[i % len(rows)][:per] for i in range(n)], per, rng)
        if sizes is not None:
            break
    if sizes is None:
        raise ValueError(
            f"no way for {n} participants on the rotation to do exactly {', '.join(map(str, counts))} trials "
            f"of {', '.join(conditions)}; change --participants or the counts"
        )
    return [Assignment(i, tuple(conditions[c] for c in rows[i % len(rows)][: sizes[i]])) for i in range(n)]


def _solve(need: list[int], rows: list[list[int]], per: int, rng: np.random.Generator) -> list[int] | None:
    """n_i in 1..per for every participant so that the first n_i of row i add up to `need`.

    Depth-first over participants with the choices in a seeded random order; prunes when a
    condition's remaining need exceeds what the remaining participants can still give.
    """
    n = len(rows)
    # can[i][c]: how many of participants i.. could still do condition c (at most once each).
    can = [[0] * len(need) for _ in range(n + 1)]
    for i in range(n - 1, -1, -1):
        can[i] = list(can[i + 1])
        for c in rows[i][:per]:
            can[i][c] += 1
    sizes = [0] * n
    steps = 0

    def go(i: int) -> bool:
        nonlocal steps
        steps += 1
        if steps > 200_000:  # bounded: a design this hard to meet is refused, not searched forever
            return False
        if i == n:
            return all(v == 0 for v in need)
        if any(need[c] > can[i][c] for c in range(len(need))):
            return False
        for k in rng.permutation(per) + 1:
            took = rows[i][:k]
            if any(need[c] == 0 for c in took):
                continue
            for c in took:
                need[c] -= 1
            sizes[i] = int(k)
            if go(i + 1):
                return True
            for c in took:
                need[c] += 1
        return False

    return sizes if go(0) else None


def parse_conditions(text: str) -> list[str]:
    """A comma-separated list of condition labels ("psi=0.001,RW", "still"); ValueError names a bad one."""
    out = [t.strip() for t in text.split(",") if t.strip()]
    if not out:
        raise ValueError("--conditions is empty")
    for c in out:
        Condition.parse(c, label=True)  # ValueError: "bad condition 'c': expected ..."
    return out


def parse_counts(text: str, n_conditions: int) -> list[int]:
    """One count for every condition, or one number for all of them."""
    try:
        counts = [int(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"expected integers, e.g. 11,16,14,13 or 10; got {text!r}") from None
    if len(counts) == 1:
        counts = counts * n_conditions
    if len(counts) != n_conditions or any(c < 0 for c in counts):
        raise ValueError(f"expected {n_conditions} counts >= 0 (or one for all), got {text!r}")
    return counts
