"""The repeated-measures models (experiments/analysis/repeated.py): recovery on known data, and equality with R's lme4."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from statsmodels.stats.multitest import multipletests

from experiments.analysis import repeated

ROOT = Path(__file__).resolve().parents[2]
ORDER = ["psi=0.001", "psi=0.005", "psi=0.01", "RW"]
EFFECT = {"psi=0.001": 0.25, "psi=0.005": 0.20, "psi=0.01": 0.15, "RW": 0.06}


def _trials(seed: int, participants: int, sd_person: float, sd_trial: float) -> pd.DataFrame:
    """Each participant does 3 trials under 3 different conditions (rotated), one row per trial."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(participants):
        u = rng.normal(0, sd_person)
        for t in range(3):
            c = ORDER[(p + t) % 4]
            rows.append({"participant_id": f"p{p:03d}", "trial": t + 1, "condition": c,
                         "a_void": EFFECT[c] + u + rng.normal(0, sd_trial), "movement": 5 + 2 * (c == "RW") + 3 * u + rng.normal(0, 0.5)})  # fmt: skip
    return pd.DataFrame(rows)


def _tasks(seed: int, participants: int, sd_person: float, sd_trial: float, sd_task: float) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(participants):
        u = rng.normal(0, sd_person)
        for t in range(3):
            c = ORDER[(p + t) % 4]
            v = rng.normal(0, sd_trial)
            for k in range(8):
                rows.append(
                    {
                        "participant_id": f"p{p:03d}",
                        "trial": t + 1,
                        "task": k + 1,
                        "condition": c,
                        "a_void": EFFECT[c] + u + v + rng.normal(0, sd_task),
                    }
                )
    return pd.DataFrame(rows)


def test_per_trial_random_intercept_recovers_a_known_intercept_variance() -> None:
    res = repeated.per_trial_mixed(_trials(1, 300, sd_person=0.1, sd_trial=0.05), ORDER, "a_void")
    assert res["converged"] and res["n_groups"] == 300 and res["reference"] == "RW"
    # True participant variance 0.01, residual 0.0025: with 300 participants each estimate is within ~15 %.
    assert res["participant_variance"] == pytest.approx(0.01, rel=0.2)
    assert res["residual_variance"] == pytest.approx(0.0025, rel=0.2)
    assert res["icc"] == pytest.approx(0.8, abs=0.05)
    for c in ORDER[:3]:
        assert res["coefficients"][c]["estimate"] == pytest.approx(EFFECT[c] - EFFECT["RW"], abs=3 * res["coefficients"][c]["se"])


def test_per_task_model_separates_participant_and_trial_variance() -> None:
    res = repeated.per_task_nested(_tasks(2, 120, sd_person=0.08, sd_trial=0.05, sd_task=0.04), ORDER)
    assert res["converged"]
    lv = res["levels"]
    assert lv["participant_id"]["n"] == 120 and lv["participant_id:trial"]["n"] == 360
    assert lv["participant_id"]["variance"] == pytest.approx(0.0064, rel=0.3)
    assert lv["participant_id:trial"]["variance"] == pytest.approx(0.0025, rel=0.3)
    assert res["residual_variance"] == pytest.approx(0.0016, rel=0.1)


def test_the_trial_level_widens_the_contrasts_when_trials_vary() -> None:
    """Tasks of one trial share its deviation: without that level their contrasts' SEs are too small."""
    d = _tasks(3, 24, sd_person=0.03, sd_trial=0.06, sd_task=0.04)
    import statsmodels.formula.api as smf

    flat = smf.mixedlm("a_void ~ C(condition, Treatment('RW'))", d, groups=d["participant_id"]).fit(reml=True)
    nested = repeated.per_task_nested(d, ORDER)
    se_flat = flat.bse_fe["C(condition, Treatment('RW'))[T.psi=0.001]"]
    assert nested["coefficients"]["psi=0.001"]["se"] > 1.3 * se_flat


def test_pairs_are_holm_adjusted_wald_contrasts_of_the_fixed_effects() -> None:
    res = repeated.per_trial_mixed(_trials(4, 30, sd_person=0.05, sd_trial=0.05), ORDER, "a_void")
    raw = [p["p"] for p in res["pairs"]]
    np.testing.assert_allclose([p["p_adj"] for p in res["pairs"]], multipletests(raw, method="holm")[1], rtol=1e-12)
    by = {(p["a"], p["b"]): p for p in res["pairs"]}
    co = res["coefficients"]
    # b - a with RW the reference: psi=0.01 minus psi=0.001 is the difference of their coefficients.
    assert by[("psi=0.001", "psi=0.01")]["diff"] == pytest.approx(co["psi=0.01"]["estimate"] - co["psi=0.001"]["estimate"])
    assert by[("psi=0.001", "RW")]["diff"] == pytest.approx(-co["psi=0.001"]["estimate"])
    assert len(res["pairs"]) == 6 and res["omnibus"]["df_num"] == 3 and res["omnibus"]["p"] < 1e-6
    # 90 trials of 30 participants: between-within df 90 - 30 - 3.
    assert res["omnibus"]["df_den"] == 57


def test_disagreements_name_a_pair_the_two_analyses_judge_differently() -> None:
    paper = {
        "avoid": {"anova": {"p": 0.001}, "tukey": [{"a": "psi=0.001", "b": "RW", "p_adj": 0.01}]},
        "bayes": {"RW": {"p_mu1_positive": 0.97}},
    }
    rm = {
        "avoid": {"omnibus": {"p": 0.2}, "pairs": [{"a": "psi=0.001", "b": "RW", "p_adj": 0.3}]},
        "bayes": {"RW": {"p_mu1_positive": 0.80}},
    }
    out = repeated.disagreements(paper, rm)
    assert len(out) == 3
    assert "ANOVA finds a condition effect" in out[0] and "does not" in out[0]
    assert "RW vs psi=0.001" in out[1] and "Bayes, RW" in out[2]
    assert repeated.disagreements(paper, {"avoid": {"omnibus": {"p": 0.01}, "pairs": [{"a": "psi=0.001", "b": "RW", "p_adj": 0.02}]}}) == []


def test_pair_p_values_use_t_with_between_within_df() -> None:
    import scipy.stats

    res = repeated.per_trial_mixed(_trials(8, 6, sd_person=0.05, sd_trial=0.08), ORDER, "a_void")
    c = res["coefficients"]["psi=0.001"]
    assert c["p"] == pytest.approx(2 * scipy.stats.t.sf(abs(c["estimate"] / c["se"]), 18 - 6 - 3))


def test_too_few_participants_say_why() -> None:
    d = _trials(5, 8, 0.1, 0.05).drop_duplicates("participant_id")
    res = repeated.per_trial_mixed(d, ORDER, "a_void")
    assert not res["converged"] and "more than one trial" in res["error"]


R_SCRIPT = """
suppressMessages(library(lme4))
args <- commandArgs(trailingOnly = TRUE)
d <- read.csv(args[1], stringsAsFactors = FALSE)
d$y <- d[[args[2]]]
d <- d[!is.na(d$y), ]
d$cond <- relevel(factor(d$condition), ref = "RW")
f <- if (args[3] == "trial") y ~ cond + (1 | participant_id) else y ~ cond + (1 | participant_id) + (1 | participant_id:trial)
m <- lmer(f, data = d, REML = TRUE, control = lmerControl(optimizer = "bobyqa", optCtrl = list(maxfun = 1e5)))
s <- coef(summary(m))
out <- data.frame(term = sub("^cond", "", rownames(s)), estimate = s[, 1], se = s[, 2])
out$term[out$term == "(Intercept)"] <- "Intercept"
write.csv(out, stdout(), row.names = FALSE)
"""


def _lme4(csv: Path, measure: str, unit: str, tmp: Path) -> pd.DataFrame:
    rscript = shutil.which("Rscript")
    assert rscript, (
        "Rscript is missing: `make test` installs r-base-core and r-cran-lme4 (apt); run `apt-get install r-base-core r-cran-lme4`"
    )
    script = tmp / "lme4.R"
    script.write_text(R_SCRIPT)
    run = subprocess.run([rscript, str(script), str(csv), measure, unit], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    from io import StringIO

    return pd.read_csv(StringIO(run.stdout)).set_index("term")


def _agree(ours: dict, theirs: pd.DataFrame) -> None:
    assert set(ours) == set(theirs.index)
    for term, c in ours.items():
        assert c["estimate"] == pytest.approx(theirs.loc[term, "estimate"], abs=1e-3), term
        assert c["se"] == pytest.approx(theirs.loc[term, "se"], abs=1e-3), term


@pytest.mark.parametrize("measure", ["a_void", "movement"])
def test_per_trial_mixed_model_equals_lme4_on_the_reproductions_per_trial_data(measure: str, tmp_path: Path) -> None:
    csv = ROOT / "docs" / "reproduction" / "per_trial.csv"
    ours = repeated.per_trial_mixed(pd.read_csv(csv), ORDER, measure)
    assert ours["converged"] and ours["n_groups"] == 23
    _agree(ours["coefficients"], _lme4(csv, measure, "trial", tmp_path))


def test_per_trial_mixed_model_equals_lme4_with_a_large_participant_variance(tmp_path: Path) -> None:
    csv = tmp_path / "per_trial.csv"
    _trials(6, 23, sd_person=0.06, sd_trial=0.05).to_csv(csv, index=False)
    ours = repeated.per_trial_mixed(pd.read_csv(csv), ORDER, "a_void")
    assert ours["participant_variance"] > 0.001
    _agree(ours["coefficients"], _lme4(csv, "a_void", "trial", tmp_path))


def test_per_task_nested_model_equals_lme4(tmp_path: Path) -> None:
    csv = tmp_path / "tasks.csv"
    _tasks(7, 23, sd_person=0.04, sd_trial=0.04, sd_task=0.05).to_csv(csv, index=False)
    ours = repeated.per_task_nested(pd.read_csv(csv), ORDER)
    _agree(ours["coefficients"], _lme4(csv, "a_void", "task", tmp_path))


# Compiling a new model graph with numba takes most of this test: about a minute on a quiet
# 2-core machine, over 300 s (the suite's default limit) when the machine is shared.
@pytest.mark.timeout(1200)
def test_bayesian_model_with_a_participant_level_recovers_its_sd_and_the_trial_order() -> None:
    """Participants' intercepts spread with SD 0.15 and a_void rising 0.05 per trial: the
    participant-level model finds both (the paper's model has no place for either)."""
    from experiments.analysis import bayes

    rng = np.random.default_rng(9)
    rows = []
    for p in range(24):
        u = rng.normal(0, 0.15)
        for t in range(3):
            c = ORDER[(p + t) % 4]
            b0 = EFFECT[c] + u + 0.05 * t + rng.normal(0, 0.02)
            rows += [{"trial_id": f"p{p}/{t}", "participant_id": f"p{p}", "condition": c, "m": float(m), "order": float(t),
                      "a_void": b0 + rng.normal(0, 0.03)} for m in range(1, 9)]  # fmt: skip
    d = pd.DataFrame(rows)
    fit = bayes.fit(d, ORDER, chains=2, iterations=700, warmup=350, seed=3, cores=1, covariates=("order",), participant_level=True)
    assert 0.09 < fit.mcmc["sigma_p_mean"] < 0.25
    assert fit.mcmc["gamma_mean"]["order"] == pytest.approx(0.05, abs=0.02)
    assert fit.mcmc["rhat_max"] < 1.05
    assert fit.mcmc["target_accept"] == 0.95  # recorded: the participant level samples more carefully
