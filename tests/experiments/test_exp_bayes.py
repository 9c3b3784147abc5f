"""The hierarchical model of paper Eq. 8-10 recovers values it was given."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from experiments.analysis.bayes import check_mcmc_settings, fit
from experiments.data.schema import InputError

TRUE_MU0 = {"psi=0.001": 0.20, "psi=0.01": 0.30, "RW": 0.25}
TRUE_MU1 = {"psi=0.001": 0.02, "psi=0.01": 0.0, "RW": -0.02}  # rising, flat, falling
SIGMA0, SIGMA1, SIGMA2 = 0.03, 0.004, 0.04
POLE_TASKS = [1, 2, 4, 5, 6, 8, 9, 10]  # objects at 3 and 7 leave gaps in m


def _planted(seed: int = 11, trials: int = 16) -> pd.DataFrame:
    """Data drawn from Eq. 8-10 with the values above."""
    rng = np.random.default_rng(seed)
    rows = []
    for cond in TRUE_MU0:
        for i in range(trials):
            b0 = rng.normal(TRUE_MU0[cond], SIGMA0)
            b1 = rng.normal(TRUE_MU1[cond], SIGMA1)
            for m in POLE_TASKS:
                rows.append({"trial_id": f"{cond}/{i}", "condition": cond, "m": m, "a_void": rng.normal(b1 * m + b0, SIGMA2)})
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def recovered():
    return fit(_planted(), list(TRUE_MU0), chains=4, iterations=1500, warmup=700, seed=5)


def test_true_values_fall_inside_the_95_percent_intervals(recovered) -> None:
    for cond in TRUE_MU0:
        s = recovered.summary[cond]
        assert s["mu0_q025"] < TRUE_MU0[cond] < s["mu0_q975"], cond
        assert s["mu1_q025"] < TRUE_MU1[cond] < s["mu1_q975"], cond
        assert s["mu1_q025"] < s["mu1_q10"] < s["mu1_mean"] < s["mu1_q90"] < s["mu1_q975"]


def test_probability_of_a_positive_slope_follows_the_planted_sign(recovered) -> None:
    p = {c: recovered.summary[c]["p_mu1_positive"] for c in TRUE_MU0}
    assert p["psi=0.001"] > 0.99
    assert 0.1 < p["psi=0.01"] < 0.9
    assert p["RW"] < 0.01


def test_chains_converge(recovered) -> None:
    for s in recovered.summary.values():
        assert s["rhat_max"] < 1.01
        assert s["ess_min"] > 400
    assert recovered.mcmc["draws"] == 4 * 800
    assert recovered.mcmc["divergences"] == 0
    assert recovered.mcmc["target_accept"] == 0.8  # the paper's model at the samplers' default


def test_curves_follow_the_posterior_means(recovered) -> None:
    c = recovered.curves["psi=0.001"]
    s = recovered.summary["psi=0.001"]
    assert c["mean"][0] == pytest.approx(s["mu0_mean"] + s["mu1_mean"], rel=1e-9)
    assert np.all(c["pred_low"] < c["low"]) and np.all(c["high"] < c["pred_high"])


@pytest.mark.parametrize(
    ("chains", "it", "warmup", "msg"), [(4, 1000, 1000, "must be smaller than --iter"), (0, 10, 5, "--chains"), (4, 10, 0, "--warmup")]
)
def test_bad_mcmc_settings_are_input_errors(chains: int, it: int, warmup: int, msg: str) -> None:
    with pytest.raises(InputError, match=msg):
        check_mcmc_settings(chains, it, warmup)


def test_the_three_spreads_are_recovered(recovered) -> None:
    # Posterior means within a factor the data can resolve: 48 trials give the trial-level
    # SDs to ~+-25 %, 384 observations sigma2 to a few %. A sigma left to its prior
    # (HalfNormal: mean 0.4 for sigma0, 0.08 for sigma1) is far outside these bands.
    m = recovered.mcmc
    assert 0.6 * SIGMA0 < m["sigma0_mean"] < 1.6 * SIGMA0, m["sigma0_mean"]
    assert 0.3 * SIGMA1 < m["sigma1_mean"] < 3 * SIGMA1, m["sigma1_mean"]  # 0.004 per movement: the data see it only roughly
    assert 0.9 * SIGMA2 < m["sigma2_mean"] < 1.1 * SIGMA2, m["sigma2_mean"]


def test_predictive_interval_width_follows_the_three_spreads(recovered) -> None:
    # A new trial's a_void at m is mu0 + mu1 m + (trial intercept, slope) + noise:
    # SD sqrt(sigma0^2 + m^2 sigma1^2 + sigma2^2), widened by the posterior spread of the
    # line itself. Its 95 % interval is 2 * 1.96 of that SD (up to Monte Carlo error and the
    # posterior spread of the sigmas: measured within 4 %, so 8 %; leaving out sigma0 alone
    # narrows it by about 20 %).
    m = recovered.mcmc
    for cond, c in recovered.curves.items():
        line_sd = (c["high"] - c["low"]) / (2 * 1.96)
        sd = np.sqrt(m["sigma0_mean"] ** 2 + c["m"] ** 2 * m["sigma1_mean"] ** 2 + m["sigma2_mean"] ** 2 + line_sd**2)
        assert c["pred_high"] - c["pred_low"] == pytest.approx(2 * 1.96 * sd, rel=0.08), cond


def test_spreads_by_condition_give_a_noisier_condition_its_own_width() -> None:
    # psi=0.001's trials are three times as noisy as the others' (residuals and slopes), as in
    # today's simulated participant (docs/reproduction/POWER.md). Sharing the spreads, as the
    # paper's model does, lends it the others' smaller ones and narrows its mu1 interval; its
    # own spreads are recovered with `spreads_by_condition`, and the interval widens.
    rng = np.random.default_rng(23)
    noise = {"psi=0.001": 3.0, "psi=0.01": 1.0, "RW": 1.0}
    rows = []
    for cond, k in noise.items():
        for i in range(14):
            b0, b1 = rng.normal(TRUE_MU0[cond], SIGMA0), rng.normal(TRUE_MU1[cond], k * SIGMA1)
            for m in POLE_TASKS:
                rows.append({"trial_id": f"{cond}/{i}", "condition": cond, "m": m, "a_void": rng.normal(b1 * m + b0, k * SIGMA2)})
    data = pd.DataFrame(rows)
    shared = fit(data, list(noise), chains=2, iterations=1200, warmup=600, seed=3, cores=1)
    own = fit(data, list(noise), chains=2, iterations=1200, warmup=600, seed=3, cores=1, spreads_by_condition=True)
    for cond, k in noise.items():
        assert own.summary[cond]["sigma2_mean"] == pytest.approx(k * SIGMA2, rel=0.15), cond
    assert shared.summary["psi=0.001"]["sigma2_mean"] < 0.75 * own.summary["psi=0.001"]["sigma2_mean"]

    def width(f, cond: str) -> float:
        return f.summary[cond]["mu1_q975"] - f.summary[cond]["mu1_q025"]

    assert width(own, "psi=0.001") > 1.2 * width(shared, "psi=0.001")
    assert own.mcmc["spreads_by_condition"] and not shared.mcmc["spreads_by_condition"]


def test_a_model_compiled_for_one_data_set_fits_another_as_a_fresh_compile_does() -> None:
    """The process keeps a compiled model per design (bayes.compiled_model) and gives it the
    next data set's arrays: its draws must be those of a model compiled for that data set.
    Every array differs between the two sets (outcomes, m, which condition and participant a
    trial has, the covariate, and their length), and so do the labels of the trials and the
    participants, in the model that uses them all."""
    from experiments.analysis import bayes

    def planted(seed: int, shift: int, label: str) -> pd.DataFrame:
        d = _planted(seed=seed, trials=4)
        trial = d["trial_id"].map({t: k for k, t in enumerate(dict.fromkeys(d["trial_id"]))})
        conds = list(TRUE_MU0)
        return d.assign(
            trial_id=label + "t" + trial.astype(str),  # as many trials and people in both sets: one design
            condition=[conds[(k + shift) % 3] for k in trial],
            participant_id=[f"{label}p{(k + shift) % 3}" for k in trial],
            m=d["m"] + shift,
            order=(trial + shift) % 4 * 0.1,
        )

    a, b = planted(1, 0, "a"), planted(2, 1, "b").iloc[3:]  # b lacks three of a's rows, not a trial
    kw = dict(chains=1, iterations=120, warmup=60, seed=9, spreads_by_condition=True, participant_level=True, covariates=("order",))
    bayes._COMPILED.clear()
    fresh = fit(b, list(TRUE_MU0), **kw)
    bayes._COMPILED.clear()
    fit(a, list(TRUE_MU0), **kw)  # compiles for a; b then reuses it
    reused = fit(b, list(TRUE_MU0), **kw)
    assert len(bayes._COMPILED) == 1 and reused.mcmc["compile_seconds"] < fresh.mcmc["compile_seconds"] / 5
    for c in TRUE_MU0:
        np.testing.assert_array_equal(reused.draws[c]["mu1"], fresh.draws[c]["mu1"])
        np.testing.assert_array_equal(reused.draws[c]["mu0"], fresh.draws[c]["mu0"])
    assert reused.mcmc["gamma_mean"] == fresh.mcmc["gamma_mean"] and reused.mcmc["sigma_p_mean"] == fresh.mcmc["sigma_p_mean"]

    # What fixes the shapes keys the cache: the number of trials and participants, not the rows,
    # and their labels only when a kept variable is labelled by them.
    def key(data: pd.DataFrame, kept: tuple[str, ...] = bayes.SUMMARISED) -> tuple:
        return bayes.design(data, list(TRUE_MU0), ("order",), True, True).key(kept)

    assert key(b.iloc[:-8]) != key(b)
    assert key(b.assign(participant_id="p0")) != key(b)
    assert key(a) == key(b) and key(a, ("mu0", "z0")) != key(b, ("mu0", "z0")) and key(a, ("zp",)) != key(b, ("zp",))
