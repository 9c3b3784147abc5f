"""The fit's clearance r0 (marginalised, docs/FIT.md): the likelihood's clearance rule is the
simulated participant's own at every r0 of the grid, and the fitted clearance follows the
participant's."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from experiments.fit import CLEAR_GRID, FitSettings, _states, fit_trial, residuals, series
from experiments.simulate import _one_trial
from model.params import DT, FieldConfig, ParticipantConfig, State


def _person(clearance: float, perceive: bool = True) -> ParticipantConfig:
    base = ParticipantConfig(psi=-0.02, initial=State(c=-0.4, a=-0.3))
    b = base.behaviour.model_copy(update={"personal_distance": clearance, "min_distance": min(base.behaviour.min_distance, clearance)})
    noise = {} if perceive else {"perceive_pos_sd": 0.0, "perceive_yaw_sd_deg": 0.0}
    return base.model_copy(update={"behaviour": b, **noise})


def _trial(person: ParticipantConfig, seed: int) -> pd.DataFrame:
    rows, _, _ = _one_trial((0, 1, "psi=0.01", np.random.SeedSequence(seed), person, FieldConfig(), None))
    return rows[rows["phase"] == "trial"].sort_values("tick")


@pytest.mark.parametrize("clearance", [0.7, 1.3])
def test_residuals_vanish_at_the_true_parameters_and_clearance(clearance: float) -> None:
    """With no perception error the model at the truth predicts the logged yaw; at another
    clearance of the grid it predicts fewer of the rows the clearance rule turned."""
    person = _person(clearance, perceive=False)
    rows = _trial(person, 3)
    settings = FitSettings(participant=person)
    s = series(rows, settings)
    c = _states(s, np.array([person.psi]), np.array([person.initial.c]), person.baseline_rate * DT)
    j = int(np.argmin(np.abs(CLEAR_GRID - clearance)))
    exact = np.abs(residuals(s, c, settings, j)[:, 0, 0]) < 1e-6
    assert exact.mean() > 0.9, f"only {exact.mean():.1%} of {len(exact)} scored rows predicted"
    other = len(CLEAR_GRID) - 1 - j
    assert (np.abs(residuals(s, c, settings, other)[:, 0, 0]) < 1e-6).sum() < exact.sum()


def test_the_fitted_clearance_follows_the_participants() -> None:
    fits = [fit_trial(_trial(_person(r0), 4)) for r0 in (0.7, 1.5)]
    assert fits[0].clearance < fits[1].clearance
    for f in fits:
        assert f.joint is not None and f.joint.shape == (len(CLEAR_GRID), *f.posterior.shape)
        assert f.joint.sum() == pytest.approx(1.0) and np.allclose(f.joint.sum(axis=0), f.posterior)
