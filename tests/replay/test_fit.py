"""`hai fit` on a small simulated export: fits.csv in its shape, intervals around the
estimates, a posterior-predictive figure per trial; the likelihood's pieces against the
simulated participant's own code."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from app.cli.main import app
from experiments.fitting.fit import PSI_GRID, _states, series
from model.params import DT, ParticipantConfig
from model.update import consider_bounded

runner = CliRunner()


def test_hai_fit_writes_fits_csv_and_one_figure_per_trial(one_trial_export: Path, tmp_path: Path) -> None:
    out = tmp_path / "fit"
    r = runner.invoke(app, ["fit", str(one_trial_export), "--out", str(out), "--no-progress", "--workers", "1", "--ppc-draws", "1"])
    assert r.exit_code == 0, r.output
    fits = pd.read_csv(out / "fits.csv")
    assert list(fits["condition"]) == ["psi=0.01"] and len(fits) == 1
    for name in ("psi", "c0"):
        assert (fits[f"{name}_lo90"] <= fits[name]).all() and (fits[name] <= fits[f"{name}_hi90"]).all()
    assert fits["psi"].between(PSI_GRID[0], PSI_GRID[-1]).all() and fits["c0"].between(-1, 1).all()
    assert (fits["n_ticks"] > 50).all() and fits["note"].isna().all()
    figures = sorted(p.name for p in (out / "figures").iterdir())
    assert figures == ["fit-sim-001-trial1.png"]
    # One trial pooled is that trial's posterior again.
    people = pd.read_csv(out / "fits_participants.csv")
    assert list(people["participant_id"]) == ["sim-001"] and list(people["n_trials"]) == [1]
    for name in ("psi", "c0", "psi_lo90", "psi_hi90", "c0_lo90", "c0_hi90"):
        assert people[name].iloc[0] == pytest.approx(fits[name].iloc[0], abs=1e-9), name


def test_bad_input_is_exit_2(tmp_path: Path) -> None:
    r = runner.invoke(app, ["fit", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "no such folder" in r.output


def test_the_state_recursion_is_the_participants_g(one_trial_export: Path) -> None:
    """The vectorised state of the fit equals model/update.py's consider_bounded, tick for tick
    (its gap term on the rows it saw the robot, the pull alone on the rows it did not)."""
    s = pd.read_csv(one_trial_export / "samples.csv")
    rows = s[(s["participant_id"] == "sim-001") & (s["phase"] == "trial")].sort_values("tick")
    ts = series(rows)
    pull = ParticipantConfig().baseline_rate * DT
    psi, c0 = np.array([-0.02]), np.array([0.4])
    c = _states(ts, psi, c0, pull)[:, 0, 0]
    state, k, want = (0.4, 0.0), 0, []
    for t in range(len(ts.update)):
        if ts.update[t]:
            state = consider_bounded(state, (0.0, ts.est_a[t]), -0.02, (0.4, 0.0), pull)
        elif ts.relax is not None and ts.relax[t]:  # out of view: nothing to consider, it relaxes
            state = consider_bounded(state, (0.0, ts.est_a[t]), 0.0, (0.4, 0.0), pull)
        if ts.lik[t]:
            want.append(state[0])
            k += 1
    assert c == pytest.approx(np.array(want), abs=1e-12) and k == len(c) > 50
    assert ts.relax is not None and ts.relax.any()  # the default participant lost the robot from its view at times


def test_a_fit_retempered_equals_the_fit_at_that_temperature(one_trial_export: Path) -> None:
    """The temperature rule (experiments/fitting/fit_diagnose.py --temperatures) re-tempers kept fits
    instead of fitting again at every T: the same posterior as a fit at that T."""
    from experiments.fitting.fit import FitSettings, fit_trial
    from experiments.fitting.fit_diagnose import retemper

    s = pd.read_csv(one_trial_export / "samples.csv")
    rows = s[(s["participant_id"] == "sim-001") & (s["phase"] == "trial")].sort_values("tick")
    base = FitSettings()
    again = fit_trial(rows, FitSettings(temperature=base.temperature * 3))
    first = fit_trial(rows, base)
    moved = retemper(first, base, base.temperature * 3)
    assert moved.posterior == pytest.approx(again.posterior, abs=1e-12)
    got, want = (
        (moved.psi, moved.psi_lo, moved.psi_hi, moved.c0_lo, moved.c0_hi),
        (again.psi, again.psi_lo, again.psi_hi, again.c0_lo, again.c0_hi),
    )
    assert got == pytest.approx(want, abs=1e-12)
    assert moved.c0_hi - moved.c0_lo < first.c0_hi - first.c0_lo  # a higher T narrows: the two fits differ


def test_the_temperature_rule_takes_the_coverage_nearest_nominal() -> None:
    from experiments.fitting.fit_diagnose import choose

    scan = [{"temperature": t, "coverage90_c0": c} for t, c in [(0.1, 0.944), (0.15, 0.907), (0.16, 0.889), (0.2, 0.852)]]
    assert choose(scan) == 0.15
    tied = [{"temperature": t, "coverage90_c0": c} for t, c in [(0.1, 0.926), (0.16, 0.889), (0.17, 0.889)]]
    assert choose(tied) == 0.17  # 0.889 is nearer 0.90 than 0.926; of the tied, the narrower intervals
