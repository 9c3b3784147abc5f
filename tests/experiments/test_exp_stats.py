"""ANOVA, Tukey HSD and the mixed model (docs/DATA.md, Statistics)."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest
from statsmodels.stats.multicomp import pairwise_tukeyhsd

from experiments.analysis.stats import anova, by_condition, compare, mixed_model, tukey

CONDS = ["psi=0.001", "psi=0.005", "psi=0.01", "RW"]
N = [11, 16, 14, 13]


def _exact_group(n: int, mean: float, sd: float) -> np.ndarray:
    """n values with sample mean `mean` and ddof=1 SD `sd` exactly."""
    z = np.linspace(-1.0, 1.0, n) ** 3  # any non-constant vector will do
    z = (z - z.mean()) / z.std(ddof=1)
    return mean + sd * z


def _paper_groups(means: list[float], sds: list[float]) -> dict[str, np.ndarray]:
    return {c: _exact_group(n, m, s) for c, n, m, s in zip(CONDS, N, means, sds)}


# The paper (§3.5) reports F(3,50) = 5.08, f = 0.55 for a_void and F(3,50) = 21.13, f = 1.13
# for movement. The constants asserted here are not those: they are the closed form of
# one-way ANOVA for groups built to have exactly the paper's *printed* summaries (means
# and SDs rounded to two decimals, its group sizes). For a_void the rounding alone moves
# F anywhere in 3.7-6.7 (summaries drawn within +-0.005), so 5.08 is consistent with
# them; for movement it moves F only within 22.86-22.94, so the reported 21.13 was
# computed on something the paper does not print (docs/TESTING.md has the check).
PAPER_REPORTED_F = {"a_void": 5.08, "movement": 21.13}  # for the reader: not asserted, see above
F_OF_ROUNDED_SUMMARIES = {"a_void": 4.99, "movement": 22.90}
F_EFFECT_OF_ROUNDED_SUMMARIES = {"a_void": 0.55, "movement": 1.17}


def test_construction_has_the_papers_summaries() -> None:
    g = _paper_groups([0.29, 0.22, 0.21, 0.20], [0.04, 0.06, 0.06, 0.08])
    s = by_condition(g)
    assert [s[c]["n"] for c in CONDS] == N
    assert s["psi=0.001"]["mean"] == pytest.approx(0.29) and s["RW"]["sd"] == pytest.approx(0.08)


def test_anova_on_groups_with_the_papers_rounded_a_void_summaries() -> None:
    a = anova(_paper_groups([0.29, 0.22, 0.21, 0.20], [0.04, 0.06, 0.06, 0.08]))
    assert (a["df_between"], a["df_within"]) == (3, 50)
    assert round(a["F"], 2) == F_OF_ROUNDED_SUMMARIES["a_void"]
    assert round(a["cohens_f"], 2) == F_EFFECT_OF_ROUNDED_SUMMARIES["a_void"]
    assert a["p"] < 0.01
    assert a["cohens_f"] == pytest.approx(np.sqrt(a["eta_sq"] / (1 - a["eta_sq"])))


def test_anova_on_groups_with_the_papers_rounded_movement_summaries() -> None:
    a = anova(_paper_groups([6.15, 7.04, 7.51, 23.29], [2.23, 1.73, 1.55, 12.24]))
    assert (a["df_between"], a["df_within"]) == (3, 50)
    assert round(a["F"], 2) == F_OF_ROUNDED_SUMMARIES["movement"]
    assert round(a["cohens_f"], 2) == F_EFFECT_OF_ROUNDED_SUMMARIES["movement"]


def test_cohens_f_equals_the_sums_of_squares_definition() -> None:
    g = _paper_groups([6.15, 7.04, 7.51, 23.29], [2.23, 1.73, 1.55, 12.24])
    allv = np.concatenate(list(g.values()))
    ss_b = sum(v.size * (v.mean() - allv.mean()) ** 2 for v in g.values())
    ss_t = ((allv - allv.mean()) ** 2).sum()
    eta = ss_b / ss_t
    assert anova(g)["cohens_f"] == pytest.approx(np.sqrt(eta / (1 - eta)))


def test_tukey_diff_is_mean_b_minus_mean_a_and_matches_statsmodels() -> None:
    g = _paper_groups([0.29, 0.22, 0.21, 0.20], [0.04, 0.06, 0.06, 0.08])
    res = tukey(g)
    assert [(r["a"], r["b"]) for r in res] == [(a, b) for i, a in enumerate(CONDS) for b in CONDS[i + 1 :]]
    first = res[0]
    assert first["diff"] == pytest.approx(0.22 - 0.29)
    assert first["ci_low"] < first["diff"] < first["ci_high"]
    values = np.concatenate(list(g.values()))
    labels = np.concatenate([[c] * len(v) for c, v in g.items()])
    sm = pairwise_tukeyhsd(values, labels)
    # statsmodels orders its pairs as itertools.combinations of its sorted group names.
    pairs = itertools.combinations(sm.groupsunique, 2)
    sm_p = {(str(a), str(b)): p for (a, b), p in zip(pairs, sm.pvalues)}
    for r in res:
        p = sm_p.get((r["a"], r["b"]), sm_p.get((r["b"], r["a"])))
        assert r["p_adj"] == pytest.approx(p, abs=2e-3)


def test_compare_drops_missing_values_and_keeps_order() -> None:
    values = pd.Series([1.0, 2.0, np.nan, 4.0, 5.0, 7.0])
    conds = pd.Series(["RW", "RW", "RW", "psi=0.01", "psi=0.01", "psi=0.01"])
    r = compare(values, conds, ["psi=0.01", "RW"])
    assert list(r["by_condition"]) == ["psi=0.01", "RW"]
    assert r["by_condition"]["RW"] == {"n": 2, "mean": 1.5, "sd": pytest.approx(np.sqrt(0.5))}
    assert r["anova"]["df_within"] == 3
    assert r["tukey"][0]["diff"] == pytest.approx(1.5 - 16 / 3)


def test_anova_with_one_condition_says_why_it_has_no_f() -> None:
    a = anova({"RW": np.array([1.0, 2.0, 3.0])})
    assert a["F"] is None and "two conditions" in a["note"]


def test_mixed_model_recovers_a_condition_effect() -> None:
    rng = np.random.default_rng(0)
    rows = []
    for p in range(20):
        u = rng.normal(0, 0.03)  # participant intercept
        for cond in rng.choice(CONDS, size=3, replace=False):
            for _ in range(8):
                rows.append(
                    {"participant_id": f"P{p}", "condition": cond, "a_void": 0.2 + 0.08 * (cond == "psi=0.001") + u + rng.normal(0, 0.05)}
                )
    m = mixed_model(pd.DataFrame(rows), CONDS)
    assert m["converged"] and m["reference"] == "RW"
    assert (m["n_obs"], m["n_groups"]) == (480, 20)
    c = m["coefficients"]["psi=0.001"]
    assert c["ci_low"] < 0.08 < c["ci_high"] and c["p"] < 0.001
    assert m["coefficients"]["psi=0.01"]["p"] > 0.001
    assert m["group_variance"] > 0


def _mixed_data(seed: int = 0, participants: int = 12) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(participants):
        u = rng.normal(0, 0.04)  # participant intercept
        for cond in rng.choice(CONDS, size=3, replace=False):
            for _ in range(8):
                rows.append(
                    {"participant_id": f"P{p}", "condition": cond, "a_void": 0.2 + 0.08 * (cond == "psi=0.001") + u + rng.normal(0, 0.05)}
                )
    return pd.DataFrame(rows)


def test_tukey_confidence_intervals_are_statsmodels_95_percent_intervals() -> None:
    # Unequal groups and SDs, so the intervals differ between pairs.
    g = _paper_groups([6.15, 7.04, 7.51, 23.29], [2.23, 1.73, 1.55, 12.24])
    values = np.concatenate(list(g.values()))
    labels = np.concatenate([[c] * len(v) for c, v in g.items()])
    sm = pairwise_tukeyhsd(values, labels, alpha=0.05)
    # statsmodels: pairs (g1, g2) in combinations of its sorted names, interval of mean(g2) - mean(g1).
    sm_ci = {(str(a), str(b)): (float(lo), float(hi)) for (a, b), (lo, hi) in zip(itertools.combinations(sm.groupsunique, 2), sm.confint)}
    res = tukey(g)
    assert len(res) == 6
    for r in res:
        if (r["a"], r["b"]) in sm_ci:
            lo, hi = sm_ci[(r["a"], r["b"])]
        else:
            hi, lo = (-v for v in sm_ci[(r["b"], r["a"])])
        # statsmodels' studentized-range quantile is an approximation: agree to 1e-3 of the width.
        width = hi - lo
        assert r["ci_low"] == pytest.approx(lo, abs=1e-3 * width), (r["a"], r["b"])
        assert r["ci_high"] == pytest.approx(hi, abs=1e-3 * width), (r["a"], r["b"])
    # The check can tell 95 % from 90 %: statsmodels' 90 % intervals are far outside that tolerance.
    sm90 = pairwise_tukeyhsd(values, labels, alpha=0.10)
    assert np.all(np.abs((sm90.confint[:, 1] - sm90.confint[:, 0]) / (sm.confint[:, 1] - sm.confint[:, 0]) - 1) > 0.1)


@pytest.mark.filterwarnings("ignore:The MLE may be on the boundary")  # statsmodels says so at every fit here; both variances are > 0
def test_mixed_model_is_the_direct_statsmodels_reml_fit() -> None:
    import statsmodels.formula.api as smf

    d = _mixed_data()
    m = mixed_model(d, CONDS)
    ref = smf.mixedlm("a_void ~ C(condition, Treatment('RW'))", d, groups=d["participant_id"]).fit(reml=True)
    ml = smf.mixedlm("a_void ~ C(condition, Treatment('RW'))", d, groups=d["participant_id"]).fit(reml=False)
    assert m["method"] == "REML" and m["converged"]
    assert m["group_variance"] == pytest.approx(float(ref.cov_re.iloc[0, 0]), rel=1e-4)
    assert m["residual_variance"] == pytest.approx(float(ref.scale), rel=1e-4)
    ci = ref.conf_int()
    for name in ref.fe_params.index:
        label = "Intercept" if name == "Intercept" else name.split("[T.")[1].rstrip("]")
        c = m["coefficients"][label]
        assert c["estimate"] == pytest.approx(float(ref.fe_params[name]), rel=1e-4, abs=1e-8)
        assert c["se"] == pytest.approx(float(ref.bse_fe[name]), rel=1e-4)
        assert (c["ci_low"], c["ci_high"]) == pytest.approx((float(ci.loc[name, 0]), float(ci.loc[name, 1])), rel=1e-4, abs=1e-8)
    # Not vacuous: with 12 participants an ML fit's variances are well outside that tolerance.
    assert abs(float(ml.cov_re.iloc[0, 0]) / float(ref.cov_re.iloc[0, 0]) - 1) > 0.02
    assert abs(float(ml.bse_fe["Intercept"]) / float(ref.bse_fe["Intercept"]) - 1) > 0.01


@pytest.mark.filterwarnings("error")  # an empty or one-value group is reported, not averaged with a warning
def test_by_condition_reports_empty_and_single_value_groups_as_none() -> None:
    s = by_condition({"A": np.array([]), "B": np.array([2.0]), "C": np.array([1.0, 2.0, 4.0])})
    assert s == {
        "A": {"n": 0, "mean": None, "sd": None},
        "B": {"n": 1, "mean": 2.0, "sd": None},
        "C": {"n": 3, "mean": pytest.approx(7 / 3), "sd": pytest.approx(np.std([1, 2, 4], ddof=1))},
    }


def test_anova_without_a_defined_f_says_why_and_has_every_key() -> None:
    keys = {"F", "df_between", "df_within", "p", "cohens_f", "eta_sq", "note"}
    one = anova({"RW": np.array([1.0, 2.0, 3.0])})
    assert one == {"F": None, "df_between": 0, "df_within": 2, "p": None, "cohens_f": None, "eta_sq": None,
                   "note": "needs at least two conditions and more trials than conditions"}  # fmt: skip
    as_many_trials = anova({"A": np.array([1.0]), "B": np.array([2.0])})
    assert set(as_many_trials) == keys and as_many_trials["df_within"] == 0 and as_many_trials["F"] is None
    flat = anova({"A": np.array([1.0, 1.0]), "B": np.array([2.0, 2.0])})
    assert flat == {"F": None, "df_between": 1, "df_within": 2, "p": None, "cohens_f": None, "eta_sq": None,
                    "note": "F is undefined (no variance within conditions)"}  # fmt: skip


def test_anova_with_two_conditions_and_one_degree_of_freedom_within() -> None:
    # The smallest design ANOVA is defined for: k = 2, n = 3. Against scipy directly.
    import scipy.stats

    g = {"A": np.array([1.0, 2.0]), "B": np.array([4.0])}
    a = anova(g)
    ref = scipy.stats.f_oneway(*g.values())
    assert (a["df_between"], a["df_within"]) == (1, 1)
    assert a["F"] == pytest.approx(ref.statistic) and a["p"] == pytest.approx(ref.pvalue)
    assert a["eta_sq"] == pytest.approx(ref.statistic / (ref.statistic + 1))


@pytest.mark.filterwarnings("ignore:The MLE may be on the boundary")
def test_mixed_model_without_rw_takes_the_first_condition_present_as_reference() -> None:
    d = _mixed_data()
    d = d[d["condition"] != "RW"]
    m = mixed_model(d, ["psi=0.02", *CONDS])  # psi=0.02 and RW: in the order, not in the data
    assert m["reference"] == "psi=0.001" and m["formula"] == "a_void ~ condition + (1 | participant_id)"
    assert set(m["coefficients"]) == {"Intercept", "psi=0.005", "psi=0.01"}
    # The intercept is the reference's mean (8 pp above the others in _mixed_data).
    assert m["coefficients"]["psi=0.005"]["estimate"] == pytest.approx(-0.08, abs=0.03)


@pytest.mark.filterwarnings("ignore")  # statsmodels' convergence warnings on tiny designs are reported in the result
def test_mixed_model_needs_two_conditions_and_two_participants_and_says_so() -> None:
    d = _mixed_data()
    why = {"converged": False, "error": "needs at least two conditions and two participants"}
    one_condition = d[d["condition"] == "psi=0.001"]
    assert one_condition["participant_id"].nunique() > 2
    assert why.items() <= mixed_model(one_condition, CONDS).items()
    one_person = d[d["participant_id"] == "P0"]
    assert one_person["condition"].nunique() == 3
    assert why.items() <= mixed_model(one_person, CONDS).items()
    # The smallest design it fits: two conditions, two participants.
    two = d[d["participant_id"].isin(["P0", "P1"])]
    two = two[
        two["condition"].isin(
            sorted(set(two.loc[two["participant_id"] == "P0", "condition"]) & set(two.loc[two["participant_id"] == "P1", "condition"]))[:2]
        )
    ]
    assert two["condition"].nunique() == 2 and two["participant_id"].nunique() == 2
    m = mixed_model(two, CONDS)
    assert "error" not in m and len(m["coefficients"]) == 2 and m["n_groups"] == 2


def test_an_undefined_p_is_reported_as_none_not_nan() -> None:
    # Two identical constant groups: 0 / 0 in the studentized range, p is NaN -> None (JSON null).
    (r,) = tukey({"A": np.array([1.0, 1.0]), "B": np.array([1.0, 1.0])})
    assert r["p_adj"] is None and r["diff"] == 0.0


@pytest.mark.filterwarnings("ignore:The MLE may be on the boundary")
def test_mixed_model_reference_follows_the_order_not_the_alphabet_and_keeps_statsmodels_warnings() -> None:
    d = _mixed_data()
    d = d[d["condition"].isin(["psi=0.01", "psi=0.001"])]
    m = mixed_model(d, ["psi=0.01", "psi=0.001"])
    assert m["reference"] == "psi=0.01" and set(m["coefficients"]) == {"Intercept", "psi=0.001"}
    assert m["coefficients"]["psi=0.001"]["estimate"] == pytest.approx(0.08, abs=0.03)  # psi=0.001 is planted 0.08 higher
    # What statsmodels warned during the fit is kept, first lines only.
    assert isinstance(m["warnings"], list) and all(isinstance(w, str) and "\n" not in w for w in m["warnings"])
    assert any("boundary" in w for w in m["warnings"]), m["warnings"]


def test_mixed_model_of_no_usable_rows_says_why() -> None:
    d = _mixed_data().assign(a_void=np.nan)  # e.g. no pole task had a counted frame
    m = mixed_model(d, CONDS)
    assert (m["n_obs"], m["n_groups"], m["reference"]) == (0, 0, None)
    assert m["converged"] is False and "two conditions" in m["error"]
