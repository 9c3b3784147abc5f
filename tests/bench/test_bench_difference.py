"""`hai bench server`'s comparison of the two camera modes: the difference of a quantile,
with a bootstrap interval, because a few dozen presses against a 50 ms frame is noisy."""

from __future__ import annotations

import numpy as np

from app.bench.server import _difference


def test_a_real_shift_is_resolved_and_no_shift_is_not() -> None:
    rng = np.random.default_rng(7)
    off = list(100 + rng.uniform(0, 50, 200))  # a frame-time-like spread
    on = [x - 12 for x in rng.choice(off, 200)]  # the same spread, 12 ms sooner
    d, lo, hi = _difference(on, off, 0.5)
    assert -20 < d < -4 and lo < d < hi < 0  # sooner, and the interval says so
    d, lo, hi = _difference(list(rng.choice(off, 200)), off, 0.5)
    assert lo < 0 < hi  # the same distribution: no difference claimed


def test_too_few_presses_give_no_comparison() -> None:
    assert _difference([1.0] * 7, [2.0] * 50, 0.95) is None
