"""Intervals of recovery correlations (experiments/fitting/fit_pool.py): Fisher's z for independent units, a cluster bootstrap for trials."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.fitting.fit_pool import corr_interval


def test_independent_units_get_fishers_interval() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=40)
    y = 0.8 * x + 0.6 * rng.normal(size=40)
    r, lo, hi = corr_interval(x, y)
    assert r == pytest.approx(np.corrcoef(x, y)[0, 1])
    assert (lo, hi) == pytest.approx(
        (math.tanh(math.atanh(r) - 1.959964 / math.sqrt(37)), math.tanh(math.atanh(r) + 1.959964 / math.sqrt(37)))
    )


def test_trials_of_one_participant_widen_the_interval_as_clusters() -> None:
    """Three copies of each of 30 participants carry no more information than the 30: the bootstrap over
    participants gives about their Fisher width, not the 90 rows' narrower one."""
    rng = np.random.default_rng(2)
    x = rng.normal(size=30)
    y = 0.7 * x + 0.7 * rng.normal(size=30)
    xs, ys, ids = np.repeat(x, 3), np.repeat(y, 3), np.repeat([f"p{i}" for i in range(30)], 3)
    _, lo_rows, hi_rows = corr_interval(xs, ys)
    _, lo_c, hi_c = corr_interval(xs, ys, ids)
    _, lo_p, hi_p = corr_interval(x, y)
    assert hi_c - lo_c > 1.4 * (hi_rows - lo_rows)
    assert hi_c - lo_c == pytest.approx(hi_p - lo_p, rel=0.35)
