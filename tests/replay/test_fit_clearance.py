"""The fit's clearance r0 (marginalised, docs/FIT.md): the likelihood's clearance rule is the
simulated participant's own at every r0 of the grid, and the fitted clearance follows the
participant's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments.fitting.fit import CLEAR_GRID, FitSettings, TrialFit, _states, clearance_prior, fit_trial, residuals, series
from experiments.fitting.fit_figures import recovery_figure
from experiments.fitting.fit_recovery import pool_participants
from experiments.simulation.simulate import _one_trial
from model.params import DT, FieldConfig, ParticipantConfig, PerceptionConfig, State


def _person(clearance: float, perceive: bool = True) -> ParticipantConfig:
    # The fit's likelihood models the Ornstein-Uhlenbeck perception error with the robot
    # always in view (docs/FIT.md); the participant here perceives that way (or exactly).
    seen = PerceptionConfig(model="ou" if perceive else "exact", field_of_view_deg=None)
    base = ParticipantConfig(psi=-0.02, initial=State(c=-0.4, a=-0.3), perception=seen)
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
    # The fit's clearance rule keeps the side the participant chose and ignores headings into
    # a wall, as the participant's; it tabulates the rule on 0.5 deg heading bins, so a row
    # whose heading lies near a bin's edge can turn otherwise: 80 % (r0 0.7 m) and 93 %
    # (1.3 m) of the scored rows of this trial are predicted exactly.
    assert exact.mean() > 0.8, f"only {exact.mean():.1%} of {len(exact)} scored rows predicted"
    other = len(CLEAR_GRID) - 1 - j
    assert (np.abs(residuals(s, c, settings, other)[:, 0, 0]) < 1e-6).sum() < exact.sum()


@pytest.fixture(scope="module")
def fits() -> list[TrialFit]:
    """Two trials of a participant with a narrow clearance, one of one with a wide one."""
    return [fit_trial(_trial(_person(0.7), 4)), fit_trial(_trial(_person(0.7), 5)), fit_trial(_trial(_person(1.5), 4))]


def test_the_fitted_clearance_follows_the_participants(fits: list[TrialFit]) -> None:
    assert fits[0].clearance < fits[2].clearance and fits[1].clearance < fits[2].clearance
    for f in fits:
        assert f.joint is not None and f.joint.shape == (len(CLEAR_GRID), *f.posterior.shape)
        assert f.joint.sum() == pytest.approx(1.0) and np.allclose(f.joint.sum(axis=0), f.posterior)


def test_pooling_multiplies_the_trials_posteriors_with_the_clearances_prior_once(fits: list[TrialFit]) -> None:
    pooled = pool_participants({("p", 1): fits[0], ("p", 2): fits[1]})["p"]
    prior = clearance_prior(FitSettings().clearance_prior)
    want = fits[0].joint * fits[1].joint / prior[:, None, None]
    want /= want.sum()
    assert pooled.joint == pytest.approx(want, abs=1e-12)
    # Two trials' worth of evidence: the pooled 90 % interval of c0 is no wider than either trial's.
    assert pooled.c0_hi - pooled.c0_lo <= min(f.c0_hi - f.c0_lo for f in fits[:2]) + 1e-9


def test_recovery_figure_is_written(fits: list[TrialFit], tmp_path: Path) -> None:
    rows = [{"participant_id": f"p{k}", "trial": 1, "psi": f.psi, "psi_lo90": f.psi_lo, "psi_hi90": f.psi_hi, "c0": f.c0,
             "c0_lo90": f.c0_lo, "c0_hi90": f.c0_hi, "psi_true": -0.02 + 0.01 * k, "c0_true": -0.4 + 0.2 * k} for k, f in enumerate(fits)]  # fmt: skip
    out = recovery_figure(pd.DataFrame(rows), {(f"p{k}", 1): f for k, f in enumerate(fits)}, tmp_path / "r.png", n_profiles=3)
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
