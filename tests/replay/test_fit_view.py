"""The fit sees the robot as the participant did (experiments/fitting/fit_view.py, docs/FIT.md): only in
the 90 deg view logged as `p_face_yaw`, remembered when out of it, its motion read over 100 ms."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from experiments.fitting.fit import CLEAR_GRID, FitSettings, _states, residuals, series
from experiments.simulation.simulate import _one_trial
from model.params import DT, FieldConfig, ParticipantConfig, PerceptionConfig, State

pytestmark = pytest.mark.slow


def _person() -> ParticipantConfig:
    # The literature's perception without its errors (the log cannot hold them), with the
    # lab's 90 deg view, memory and search: what the fit can model exactly.
    seen = PerceptionConfig(distance_weber=0.0, direction_sd_deg=0.0, heading_sd_deg=0.0, speed_weber=0.0)
    return ParticipantConfig(psi=-0.02, initial=State(c=-0.4, a=-0.3), perception=seen)


def _exact_share(rows: pd.DataFrame, person: ParticipantConfig, fit_as: ParticipantConfig) -> tuple[float, int, float]:
    settings = FitSettings(participant=fit_as)
    s = series(rows, settings)
    c = _states(s, np.array([person.psi]), np.array([person.initial.c]), person.baseline_rate * DT)
    j = int(np.argmin(np.abs(CLEAR_GRID - person.behaviour.personal_distance)))
    exact = np.abs(residuals(s, c, settings, j)[:, 0, 0]) < 1e-6
    relaxed = float(s.relax.mean()) if s.relax is not None else 0.0
    return float(exact.mean()), int(exact.size), relaxed


def test_the_simulated_log_holds_where_the_participant_looked() -> None:
    rows, _, _ = _one_trial((0, 1, "RW", np.random.SeedSequence(11), _person(), FieldConfig(), None))
    off = np.abs(np.angle(np.exp(1j * (rows["p_face_yaw"] - rows["p_yaw"]).to_numpy())))
    # It walks looking ahead, and looks round (mouse-look) for a robot it lost near its way.
    assert np.median(off) < 1e-9 and off.max() > math.radians(20)


@pytest.mark.parametrize(("condition", "seed"), [("psi=0.001", 5), ("RW", 6)])
def test_at_the_truth_the_fit_predicts_a_participant_with_a_field_of_view(condition: str, seed: int) -> None:
    person = _person()
    rows, _, _ = _one_trial((0, 1, condition, np.random.SeedSequence(seed), person, FieldConfig(), None))
    rows = rows[rows["phase"] == "trial"].sort_values("tick")
    share, n, relaxed = _exact_share(rows, person, person)
    assert n > 100 and relaxed > 0.1  # the robot was out of view on many pole-task rows
    # The fit lacks only the participant's side-keeping (docs/FIT.md): most rows are exact.
    assert share > 0.8, f"only {share:.1%} of {n} scored rows predicted"
    # The same fit assuming the robot always in view (the fit before its view) predicts fewer.
    blind = person.model_copy(update={"perception": person.perception.model_copy(update={"field_of_view_deg": None})})
    assert _exact_share(rows, person, blind)[0] < share - 0.05
