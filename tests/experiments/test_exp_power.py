"""Power analysis (experiments/simulation/power.py): the detection rules, the intervals, the normal-model power against theory."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from statsmodels.stats.proportion import proportion_confint

from experiments.simulation import power
from experiments.simulation.design import PAPER_COUNTS


def test_the_paper_sized_design_is_the_papers() -> None:
    assert power.counts_for(23) == PAPER_COUNTS
    assert sum(power.counts_for(40)) == pytest.approx(54 * 40 / 23, abs=2)
    with pytest.raises(ValueError, match="at least 2"):
        power.counts_for(1)


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (37, 50)])
def test_wilson_interval_is_statsmodels(k: int, n: int) -> None:
    assert power.wilson(k, n) == pytest.approx(proportion_confint(k, n, method="wilson"), abs=1e-9)


@pytest.mark.parametrize("n", [1, 7, 50, 80, 1000])
def test_wilson_interval_holds_its_share_at_every_count(n: int) -> None:
    for k in range(n + 1):
        low, high = power.wilson(k, n)
        assert 0.0 <= low <= k / n <= high <= 1.0, (k, n, low, high)


def test_normal_power_of_the_anova_matches_the_noncentral_f() -> None:
    means, sds, counts = [0.30, 0.25, 0.22, 0.20], [0.07] * 4, [12, 12, 12, 12]
    n, k = sum(counts), 4
    grand = np.mean(means)
    lam = sum(c * (m - grand) ** 2 for c, m in zip(counts, means)) / 0.07**2
    theory = scipy.stats.ncf.sf(scipy.stats.f.ppf(0.95, k - 1, n - k), k - 1, n - k, lam)
    got = power.normal_power(means, sds, counts, reps=20_000)
    assert got["anova"] == pytest.approx(theory, abs=0.015)


def test_normal_power_of_tukey_with_two_groups_is_the_one_sided_t_power() -> None:
    """With two groups Tukey's critical range is the two-sided t test's; "first above" is one side of it."""
    n, d, sd = 15, 0.05, 0.06
    df = 2 * n - 2
    nc = d / (sd * np.sqrt(2 / n))
    theory = scipy.stats.nct.sf(scipy.stats.t.ppf(0.975, df), df, nc)
    got = power.normal_power([0.25, 0.20], [sd, sd], [n, n], reps=20_000)
    assert got["tukey_first_above_all"] == pytest.approx(theory, abs=0.015)


def test_the_papers_design_under_the_normal_model() -> None:
    """The paper's means and SDs: about 93 % for its ANOVA, about 45 % for psi=0.001 above all three others by Tukey."""
    pn = power.paper_normal(reps=20_000)
    assert pn["h1"]["anova"] == pytest.approx(0.93, abs=0.02)
    assert pn["h1"]["tukey_first_above_all"] == pytest.approx(0.45, abs=0.02)
    assert 18 <= pn["h1_tukey_80"]["trials_per_condition"] <= 22 and pn["h1_tukey_80"]["power"] >= 0.8


def test_smallest_detectable_cohens_f_has_80_percent_power() -> None:
    f = power.smallest_effects(23, 0.06, 2.0, 0.01)["cohens_f"]
    counts = power.counts_for(23)
    # Equal-spaced means with that f: sd of the group means (weighted) = f * sd.
    base = np.array([1.5, 0.5, -0.5, -1.5])
    w = np.array(counts) / sum(counts)
    base = base - (w * base).sum()
    means = base * f / np.sqrt((w * base**2).sum())
    assert power.normal_power(list(means), [1.0] * 4, counts, reps=20_000)["anova"] == pytest.approx(0.8, abs=0.02)


def _cmp(by: dict, tukey: list, p: float) -> dict:
    return {"by_condition": {c: {"n": 10, "mean": m, "sd": 0.1} for c, m in by.items()}, "anova": {"p": p}, "tukey": tukey}


def test_detection_needs_the_right_direction_and_every_pair() -> None:
    by = {"psi=0.001": 0.3, "psi=0.005": 0.2, "psi=0.01": 0.2, "RW": 0.1}
    tk = [{"a": "psi=0.001", "b": c, "diff": -0.1, "p_adj": 0.01} for c in ("psi=0.005", "psi=0.01", "RW")]
    mv = _cmp(
        {"psi=0.001": 4, "psi=0.005": 4, "psi=0.01": 4, "RW": 7},
        [{"a": c, "b": "RW", "diff": 3.0, "p_adj": 0.001} for c in ("psi=0.001", "psi=0.005", "psi=0.01")],
        0.001,
    )
    mixed = {"pairs": [dict(t, p_adj=0.2) if t["b"] == "RW" else t for t in tk]}
    got = power.detect(_cmp(by, tk, 0.001), mv, mixed, {"psi=0.001": {"p_mu1_positive": 0.96}})
    assert got == {"h1_anova": True, "h1_tukey": True, "h1_mixed": False, "h2": True, "h3": True}
    # With the by-condition fit, H2 is judged by each fit's own P(mu1 > 0).
    both = power.detect(_cmp(by, tk, 0.001), mv, mixed, {"psi=0.001": {"p_mu1_positive": 0.96}}, {"psi=0.001": {"p_mu1_positive": 0.80}})
    assert (both["h2"], both["h2_by_condition"]) == (True, False)
    # The wrong direction (psi=0.001 below the others) is not H1, however small p is.
    flipped = [dict(t, diff=0.1) for t in tk]
    got = power.detect(_cmp({**by, "psi=0.001": 0.05}, flipped, 0.001), mv, {"pairs": flipped}, {"psi=0.001": {"p_mu1_positive": 0.5}})
    assert not any(got[h] for h in ("h1_anova", "h1_tukey", "h1_mixed", "h2"))


def _sweep_rows(seed: int, low_mean: float, avoid_p: float, tukey_p: float, move_p: float, p_mu1: float) -> list[dict]:
    rows = []
    for c, m in (("psi=0.001", low_mean), ("psi=0.005", 0.2), ("psi=0.01", 0.15), ("RW", 0.1)):
        rows.append({"seed": seed, "condition": c, "avoid_mean": m, "avoid_p": avoid_p,
                     "avoid_tukey_diff_vs_lowest": None if c == "psi=0.001" else m - low_mean, "avoid_tukey_p_vs_lowest": None if c == "psi=0.001" else tukey_p,
                     "movement_tukey_diff_vs_rw": None if c == "RW" else 3.0, "movement_tukey_p_vs_rw": None if c == "RW" else move_p,
                     "p_mu1_positive": p_mu1})  # fmt: skip
    return rows


def test_power_from_a_sweeps_seeds_follows_the_detection_rules() -> None:
    import pandas as pd

    per_seed = pd.DataFrame(
        _sweep_rows(1, 0.3, 0.001, 0.01, 0.001, 0.97)
        + _sweep_rows(2, 0.3, 0.001, 0.2, 0.001, 0.5)
        + _sweep_rows(3, 0.05, 0.001, 0.01, 0.3, 0.96)
    )
    det = power.sweep_detections(per_seed)
    # Seed 3: psi=0.001 lowest, so neither H1 rule holds however small p is (its Tukey diffs are positive).
    assert det == {"h1_anova": [True, True, False], "h1_tukey": [True, False, False], "h2": [True, False, True], "h3": [True, True, False]}
    got = power.sweep_power(per_seed)
    assert got["seeds"] == 3 and got["h2"]["detected"] == 2 and (got["h2"]["low"], got["h2"]["high"]) == pytest.approx(power.wilson(2, 3))


def test_sweep_power_refuses_a_folder_without_a_sweep(tmp_path) -> None:
    from typer.testing import CliRunner

    from app.cli.main import app

    r = CliRunner().invoke(app, ["simulate", "sweep-power", str(tmp_path)])
    assert r.exit_code == 2 and "has no per_seed.csv" in r.output


def test_runs_stored_before_a_hypothesis_existed_are_left_out_of_its_share() -> None:
    det = {"h1_anova": True, "h1_tukey": False, "h1_mixed": True, "h2": True, "h3": True}
    spread = {"avoid_sd_within": 0.05, "movement_sd_within": 2.0, "mu1_sd": 0.01}
    old = [{"participants": 23, "learning_rate": 0.0, "detect": det, **spread} for _ in range(3)]
    new = [{"participants": 23, "learning_rate": 0.0, "detect": {**det, "h2_by_condition": k == 0}, **spread} for k in range(2)]
    d = power.summarise(old + new, power.PowerConfig(participants=(23,)))["designs"][0]
    assert (d["h2"]["detected"], d["h2"]["seeds"]) == (5, 5)
    assert (d["h2_by_condition"]["detected"], d["h2_by_condition"]["seeds"], d["h2_by_condition"]["power"]) == (1, 2, 0.5)
