"""Simulation-based calibration (experiments/simulation/sbc.py): the rank statistic, and one real data set of the Bayesian model."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from experiments.simulation import sbc


def _toy_ranks(posterior_sd_factor: float, shift: float, n: int = 400, L: int = 99, seed: int = 0) -> np.ndarray:
    """theta ~ N(0, 1), 5 observations y ~ N(theta, 1): the exact posterior is N(sum(y) / 6, 1 / 6).

    ``posterior_sd_factor`` != 1 or ``shift`` != 0 make the "fit" wrong."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        theta = rng.normal()
        y = rng.normal(theta, 1.0, 5)
        mean, sd = y.sum() / 6 + shift, posterior_sd_factor * np.sqrt(1 / 6)
        out.append(sbc.ranks(theta, rng.normal(mean, sd, L)))
    return np.array(out)


def test_ranks_of_the_exact_posterior_are_uniform() -> None:
    res = sbc.uniformity(_toy_ranks(1.0, 0.0), 99, 10)
    assert res["chi2_p"] > 0.01 and sum(res["counts"]) == 400 and len(res["counts"]) == 10


@pytest.mark.parametrize(("factor", "shift"), [(0.5, 0.0), (2.0, 0.0), (1.0, 0.3)])
def test_ranks_of_a_wrong_posterior_are_not_uniform(factor: float, shift: float) -> None:
    """Too narrow (U-shaped ranks), too wide (a hump), biased (a slope): each fails the test."""
    assert sbc.uniformity(_toy_ranks(factor, shift), 99, 10)["chi2_p"] < 0.001


def test_uniformity_needs_equal_bins() -> None:
    with pytest.raises(ValueError, match="multiple of bins"):
        sbc.uniformity(np.zeros(3), 98, 10)


def test_simulate_follows_the_model_with_known_parameters() -> None:
    cfg = sbc.SBCConfig()
    d = sbc.design(cfg)
    assert len(d) == 54 * 8 and d["trial_id"].nunique() == 54
    theta = (
        {f"mu0[{c}]": 0.2 for c in cfg.conditions}
        | {f"mu1[{c}]": 0.01 for c in cfg.conditions}
        | {"sigma0": 0.0, "sigma1": 0.0, "sigma2": 0.0}
    )
    theta["mu0[RW]"] = 0.5
    y = sbc.simulate(d, theta, np.random.default_rng(1))
    np.testing.assert_allclose(y, np.where(d["condition"] == "RW", 0.5, 0.2) + 0.01 * d["m"])
    theta |= {"sigma2": 0.1}
    r = sbc.simulate(d, theta, np.random.default_rng(1)) - (np.where(d["condition"] == "RW", 0.5, 0.2) + 0.01 * d["m"])
    assert np.std(r) == pytest.approx(0.1, rel=0.1)


def test_one_data_set_of_the_bayesian_model_gives_a_rank_per_parameter() -> None:
    cfg = sbc.SBCConfig(datasets=2, draws=19, thin=2, warmup=200, bins=10)
    res = [sbc.run_dataset(i, cfg) for i in range(2)]
    assert set(res[0]["ranks"]) == {f"mu{k}[{c}]" for k in (0, 1) for c in cfg.conditions} | {"sigma0", "sigma1", "sigma2"}
    assert all(0 <= v <= 19 for r in res for v in r["ranks"].values())
    # Seeded by index: the same data set again gives the same draw of theta.
    assert sbc.run_dataset(1, cfg)["theta"] == res[1]["theta"]
    s = sbc.summarise(res, cfg)
    assert set(s["parameters"]) == set(res[0]["ranks"]) and all(sum(p["counts"]) == 2 for p in s["parameters"].values())
    assert isinstance(pd.Series(s["parameters"]["sigma2"]["counts"]).sum(), np.integer)


def test_the_repeated_design_and_draw_follow_the_participants_and_the_order() -> None:
    cfg = sbc.SBCConfig(repeated=True)
    d = sbc.design(cfg)
    assert d["trial_id"].nunique() == 54 and d["participant_id"].nunique() == 23
    per_person = d.groupby("participant_id")["trial_id"].nunique()
    assert per_person.max() <= 3 and set(d.groupby("trial_id")["order"].first()) == {0.0, 1.0, 2.0}
    theta = sbc.prior_draw(np.random.default_rng(2), cfg.conditions, repeated=True)
    assert {f"sigma2[{c}]" for c in cfg.conditions} | {"sigma_p", "gamma"} <= set(theta) and "sigma2" not in theta
    # No trial or residual spread: a_void is the condition's line plus the participant's
    # intercept (one per person, the same in each of their trials) plus gamma per trial of order.
    theta |= {f"sigma{k}[{c}]": 0.0 for k in range(3) for c in cfg.conditions} | {"sigma_p": 0.2, "gamma": 0.05}
    base = d["condition"].map(lambda c: theta[f"mu0[{c}]"]) + d["condition"].map(lambda c: theta[f"mu1[{c}]"]) * d["m"]
    person = (sbc.simulate(d, theta, np.random.default_rng(3)) - base - 0.05 * d["order"]).groupby(d["participant_id"])
    assert (person.max() - person.min()).max() < 1e-12 and person.first().std() > 0.05


@pytest.mark.slow  # compiles the repeated-measures model (~20 s)
def test_one_data_set_of_the_repeated_model_gives_a_rank_per_parameter() -> None:
    cfg = sbc.SBCConfig(datasets=1, draws=19, thin=2, warmup=200, bins=10, repeated=True)
    r = sbc.run_dataset(0, cfg)
    assert set(r["ranks"]) == set(r["theta"]) and {"sigma_p", "gamma", "sigma0[RW]"} <= set(r["ranks"])
    assert all(0 <= v <= 19 for v in r["ranks"].values())


def test_cli_refuses_unequal_bins_and_power_refuses_bad_designs(tmp_path) -> None:
    from typer.testing import CliRunner

    from app.cli.main import app

    r = CliRunner().invoke(app, ["simulate", "sbc", "--datasets", "10", "--draws", "98"])
    assert r.exit_code == 2 and "must be a multiple of --bins" in r.output
    r = CliRunner().invoke(app, ["simulate", "power", "--participants", "1,10", "--seeds", "2", "--out", str(tmp_path / "p")])
    assert r.exit_code == 2 and "at least 2" in r.output
    r = CliRunner().invoke(app, ["simulate", "power", "--participants", "10,x", "--seeds", "2", "--out", str(tmp_path / "p")])
    assert r.exit_code == 2 and "integers separated by commas" in r.output
    r = CliRunner().invoke(app, ["simulate", "power", "--seeds", "0", "--out", str(tmp_path / "p")])
    assert r.exit_code == 2 and "--seeds must be at least 1" in r.output
