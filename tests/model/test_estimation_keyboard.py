"""h on people driving the keyboard avatar (experiments/simulation/recovery.py, docs/MODEL.md).

Criterion for the default: the held h (squared errors over the window) must recover
keyboard agents at least as well as the paper's one-step h and the bounded window, and
pin fewer estimates at +-1. A floor for c: better than
chance, i.e. within 0.25 of the truth more often than a guess would be (a uniform guess
on [-1, 1] is within 0.25 of a uniform truth in 23 % of cases).
"""

from __future__ import annotations

from experiments.simulation.recovery import recovery
from model.params import EstimatorConfig

CHANCE = 1 - (1 - 0.25 / 2) ** 2  # P(|U - V| <= 0.25) for U, V uniform on [-1, 1]: 0.234


def test_the_default_is_held_and_it_reads_keyboard_agents_no_worse() -> None:
    assert EstimatorConfig().method == "held"
    paper = recovery("one-step", cases=25, seed=11)
    window = recovery("window", EstimatorConfig().window_s, cases=25, seed=11)
    ours = recovery("held", EstimatorConfig().window_s, cases=25, seed=11)
    print(paper, window, ours, sep="\n")
    for other in (paper, window):
        assert ours.c_within >= other.c_within
        assert ours.saturated <= other.saturated
    assert ours.c_within > CHANCE
