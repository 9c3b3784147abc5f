"""The simulated design (experiments/simulation/design.py): the paper's counts, the server's rotation."""

from __future__ import annotations

from collections import Counter

import pytest

from app.flow.plan import rotation_conditions
from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS, assign, parse_conditions, parse_counts, rotation_rows


@pytest.mark.parametrize("seed", [1, 2, 3, 17])
def test_the_paper_design_has_23_participants_and_its_counts(seed: int) -> None:
    design = assign(PAPER_COUNTS, PAPER_CONDITIONS, seed=seed)
    assert len(design) == 23
    assert all(1 <= len(a.conditions) <= 3 for a in design)
    assert all(len(set(a.conditions)) == len(a.conditions) for a in design)
    counts = Counter(c for a in design for c in a.conditions)
    assert [counts[c] for c in PAPER_CONDITIONS] == list(PAPER_COUNTS)


def test_participants_follow_the_servers_rotation_in_order() -> None:
    # The server's own assignment of its k-th participant (app/flow/plan.py), not a copy of its table.
    for k, row in enumerate(rotation_rows(PAPER_CONDITIONS)):
        assert [PAPER_CONDITIONS[i] for i in row[:3]] == [c.label for c in rotation_conditions(k)]
    for a in assign(PAPER_COUNTS, PAPER_CONDITIONS, seed=4):
        row = [c.label for c in rotation_conditions(a.index)]
        assert list(a.conditions) == row[: len(a.conditions)]


def test_other_designs_and_bad_ones() -> None:
    assert [a.conditions for a in assign([3], ["still"])] == [("still",)] * 3
    small = assign([1, 1, 1, 1], PAPER_CONDITIONS)
    assert Counter(c for a in small for c in a.conditions) == Counter(PAPER_CONDITIONS)
    with pytest.raises(ValueError, match="cannot be shared"):
        assign(PAPER_COUNTS, PAPER_CONDITIONS, n_participants=10)
    with pytest.raises(ValueError, match="every trial count is 0"):
        assign([0, 0], ["RW", "still"])
    with pytest.raises(ValueError, match="listed twice"):
        assign([1, 1], ["RW", "RW"])


def test_parsing_conditions_and_counts() -> None:
    assert parse_conditions("still, psi=0.01,RW") == ["still", "psi=0.01", "RW"]
    with pytest.raises(ValueError, match="bad condition 'walker'"):
        parse_conditions("RW,walker")
    assert parse_counts("5", 3) == [5, 5, 5]
    with pytest.raises(ValueError, match="expected 2 counts"):
        parse_counts("1,2,3", 2)
