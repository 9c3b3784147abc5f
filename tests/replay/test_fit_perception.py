"""The fit's perception ensemble (experiments/fitting/fit_perception.py, docs/FIT.md): with no
perception error it is the fit's own estimate and state; with the model's error its draws
differ from each other, and the fit with the ensemble still fits; averaging the likelihood
over draws of no error is the single-draw fit."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from experiments.fitting.fit import C0_GRID, PSI_GRID, FitSettings, _states, expected_states, fit_trial, series
from experiments.fitting.fit_perception import perceived_acceptance, perception_errors
from experiments.simulation.simulate import _one_trial
from model.params import DT, FieldConfig, ParticipantConfig, State


@pytest.fixture(scope="module")
def rows() -> pd.DataFrame:
    person = ParticipantConfig(psi=-0.02, initial=State(c=-0.4, a=-0.3))
    out, _, _ = _one_trial((0, 1, "psi=0.01", np.random.SeedSequence(7), person, FieldConfig(), None))
    return out[out["phase"] == "trial"].sort_values("tick")


def test_with_zero_error_every_draw_is_the_fits_own_estimate(rows: pd.DataFrame) -> None:
    cfg = ParticipantConfig()
    s = series(rows)
    assert s.est_obs is not None and len(s.est_obs) > 100
    errors = perception_errors(cfg, len(s.update), 3, np.random.default_rng(1)) * 0.0
    draws = perceived_acceptance(s.est_obs, len(s.update), cfg, errors)
    assert draws.shape == (3, len(s.update))
    assert np.array_equal(draws, np.broadcast_to(s.est_a, draws.shape))


def test_with_zero_error_the_ensemble_state_is_the_single_draw_state(rows: pd.DataFrame) -> None:
    quiet = ParticipantConfig(perceive_pos_sd=0.0, perceive_yaw_sd_deg=0.0)
    settings = FitSettings(participant=quiet, perception_draws=4)
    s = series(rows, settings)
    pull = quiet.baseline_rate * DT
    assert expected_states(s, settings, pull) == pytest.approx(_states(s, PSI_GRID, C0_GRID, pull), abs=1e-12)


def test_the_errors_follow_the_models_process() -> None:
    """Stationary sd and lag-one correlation exp(-DT / tau) of model/participant.py's OU error."""
    cfg = ParticipantConfig()
    e = perception_errors(cfg, 4000, 20, np.random.default_rng(2))
    yaw = e[..., 2]
    assert np.degrees(yaw.std()) == pytest.approx(cfg.perceive_yaw_sd_deg, rel=0.05)
    assert e[..., 0].std() == pytest.approx(cfg.perceive_pos_sd, rel=0.05)
    lag1 = np.mean(yaw[:, 1:] * yaw[:, :-1]) / np.mean(yaw * yaw)
    assert lag1 == pytest.approx(np.exp(-DT / cfg.perceive_tau), abs=0.01)


def test_the_draws_differ_and_the_fit_is_reproducible(rows: pd.DataFrame) -> None:
    cfg = ParticipantConfig()
    s = series(rows)
    errors = perception_errors(cfg, len(s.update), 3, np.random.default_rng(3))
    draws = perceived_acceptance(s.est_obs, len(s.update), cfg, errors)
    assert not np.array_equal(draws[0], draws[1]) and not np.array_equal(draws[0], s.est_a)
    settings = FitSettings(perception_draws=2)
    a, b = fit_trial(rows, settings), fit_trial(rows, settings)
    assert np.array_equal(a.posterior, b.posterior)
    assert a.psi_lo <= a.psi <= a.psi_hi and a.c0_lo <= a.c0 <= a.c0_hi


def test_with_zero_error_the_likelihood_average_is_the_single_draw_fit(rows: pd.DataFrame) -> None:
    quiet = ParticipantConfig(perceive_pos_sd=0.0, perceive_yaw_sd_deg=0.0)
    single = fit_trial(rows, FitSettings(participant=quiet))
    averaged = fit_trial(rows, FitSettings(participant=quiet, perception_draws=2, perception_average="likelihood"))
    assert averaged.temper == single.temper
    assert averaged.loglik == pytest.approx(single.loglik, rel=1e-9, abs=1e-6)
    assert averaged.posterior == pytest.approx(single.posterior, abs=1e-9)


def test_an_unknown_average_is_refused(rows: pd.DataFrame) -> None:
    with pytest.raises(ValueError, match="perception_average"):
        fit_trial(rows, FitSettings(perception_draws=2, perception_average="median"))
