"""Models for repeated measures, reported beside the paper's own (docs/DATA.md, "Repeated measures").

The paper analyses each trial as an independent unit (one-way ANOVA, Tukey HSD), yet a
participant does 1-3 trials and every trial holds up to 8 pole tasks. These models keep
the paper's fixed effects and add the levels its design has:

- ``per_trial_mixed``: the per-trial mean ~ condition + (1 | participant), REML: the
  counterpart of the paper's ANOVA and Tukey HSD. Pairwise contrasts of the conditions
  are Wald t tests of the fixed effects with between-within degrees of freedom,
  Holm-adjusted over the pairs; the omnibus test is the Wald F of the condition terms.
  Estimates and SEs equal R's lme4 (tests).
- ``per_task_nested``: the per-task a_void ~ condition + (1 | participant) +
  (1 | participant:trial): the counterpart of the paper's (and our earlier) per-task mixed
  model, which has no trial level although tasks of one trial share its robot.
- ``disagreements``: where the paper's tests and these reach different conclusions at 0.05.

The Bayesian regression with a participant level, trial order and each condition's own spreads
is experiments/analysis/bayes.py's ``REPEATED`` options to ``fit``.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
import scipy.stats

from experiments.analysis.stats import _num
from experiments.data.schema import RW


def _reference(levels: Sequence[str]) -> str:
    return RW if RW in levels else levels[0]


def _gls_cov(fit: Any, d: pd.DataFrame, nested: bool) -> np.ndarray:
    """(X' V^-1 X)^-1 at the REML estimates: the fixed effects' covariance as lme4, nlme and SAS report it.

    statsmodels' own ``cov_params`` inverts the Hessian of the whole likelihood, which also
    carries the variance parameters' curvature; its SEs differ from lme4's by up to a few per cent.
    """
    X = np.asarray(fit.model.exog, dtype=float)
    var_p, scale = float(fit.cov_re.iloc[0, 0]), float(fit.scale)
    var_t = float(fit.vcomp[0]) if nested else 0.0
    info = np.zeros((X.shape[1], X.shape[1]))
    pid, trial = d["participant_id"].to_numpy(str), (d["trial"].to_numpy(str) if nested else np.zeros(len(d), str))
    for g in np.unique(pid):
        rows = np.flatnonzero(pid == g)
        t = trial[rows]
        V = scale * np.eye(len(rows)) + var_p + var_t * (t[:, None] == t[None, :])
        Xg = X[rows]
        info += Xg.T @ np.linalg.solve(V, Xg)
    return np.linalg.inv(info)


def _fixed(
    fit: Any, ref: str, levels: Sequence[str], d: pd.DataFrame, nested: bool, df: int
) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any]]:
    """Coefficients, Holm-adjusted pairwise contrasts and the omnibus test of a MixedLM fit, t and F with ``df``."""
    t = scipy.stats.t(df)
    tq = float(t.ppf(0.975))
    names = list(fit.fe_params.index)
    label = {n: ("Intercept" if n == "Intercept" else n.replace("cond[T.", "").rstrip("]")) for n in names}
    beta = fit.fe_params.to_numpy(dtype=float)
    cov = _gls_cov(fit, d, nested)
    coefs = {}
    for i, n in enumerate(names):
        se = math.sqrt(cov[i, i])
        z = beta[i] / se if se > 0 else math.nan
        coefs[label[n]] = {
            "estimate": float(beta[i]),
            "se": _num(se),
            "p": _num(2 * t.sf(abs(z))),
            "ci_low": _num(beta[i] - tq * se),
            "ci_high": _num(beta[i] + tq * se),
        }
    # A condition's mean minus the reference's is its coefficient (0 for the reference).
    index = {label[n]: i for i, n in enumerate(names) if n != "Intercept"}

    def contrast(c: str) -> np.ndarray:
        v = np.zeros(len(names))
        if c != ref:
            v[index[c]] = 1.0
        return v

    pairs = []
    for a, b in itertools.combinations(levels, 2):
        v = contrast(b) - contrast(a)
        diff, se = float(v @ beta), math.sqrt(max(float(v @ cov @ v), 0.0))
        pairs.append({"a": a, "b": b, "diff": diff, "se": _num(se), "p": _num(2 * t.sf(abs(diff / se))) if se > 0 else None,
                      "ci_low": _num(diff - tq * se), "ci_high": _num(diff + tq * se)})  # fmt: skip
    _holm(pairs)
    terms = [index[c] for c in levels if c != ref]
    b, v = beta[terms], cov[np.ix_(terms, terms)]
    try:
        F = float(b @ np.linalg.solve(v, b)) / len(terms)
        omnibus = {"F": F, "df_num": len(terms), "df_den": df, "p": _num(scipy.stats.f.sf(F, len(terms), df))}
    except np.linalg.LinAlgError:
        omnibus = {"F": None, "df_num": len(terms), "df_den": df, "p": None}
    return coefs, pairs, omnibus


def _holm(pairs: list[dict[str, Any]]) -> None:
    """Holm's step-down adjustment of the pairs' p, written to ``p_adj`` (None stays None)."""
    ok = sorted((i for i, p in enumerate(pairs) if p["p"] is not None), key=lambda i: pairs[i]["p"])
    running = 0.0
    for rank, i in enumerate(ok):
        running = max(running, min(1.0, (len(ok) - rank) * pairs[i]["p"]))
        pairs[i]["p_adj"] = running
    for p in pairs:
        p.setdefault("p_adj", None)


def _fit(d: pd.DataFrame, levels: list[str], ref: str, vc: dict[str, str] | None) -> tuple[Any, list[str]]:
    import statsmodels.formula.api as smf

    d = d.assign(cond=pd.Categorical(d["condition"], categories=[ref] + [c for c in levels if c != ref]))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        model = smf.mixedlm("y ~ cond", d, groups=d["participant_id"], re_formula="1", vc_formula=vc)
        # Powell first: statsmodels' default lbfgs alone can stop on a singular matrix near a
        # variance's boundary; Powell needs no gradient, lbfgs then polishes.
        fit = model.fit(reml=True, method=["powell", "lbfgs"])
        caught = sorted({str(x.message).splitlines()[0] for x in w})
    return fit, caught


def per_trial_mixed(per_trial: pd.DataFrame, order: Sequence[str], measure: str) -> dict[str, Any]:
    """``measure ~ condition + (1 | participant_id)`` on one row per trial, REML."""
    d = per_trial[[measure, "condition", "participant_id"]].dropna().rename(columns={measure: "y"})
    levels = [c for c in order if (d["condition"] == c).any()]
    base: dict[str, Any] = {
        "formula": f"{measure} ~ condition + (1 | participant_id)",
        "unit": "trial",
        "n_obs": int(len(d)),
        "n_groups": int(d["participant_id"].nunique()),
        "reference": _reference(levels) if levels else None,
    }
    if len(levels) < 2 or base["n_groups"] < 2 or base["n_groups"] >= base["n_obs"]:
        return base | {"converged": False, "error": "needs two conditions, two participants and a participant with more than one trial"}
    try:
        fit, caught = _fit(d, levels, base["reference"], None)
    except (np.linalg.LinAlgError, ValueError) as e:
        return base | {"converged": False, "error": f"{type(e).__name__}: {e}"}
    # Between-within df (SAS's DDFM=BW): condition varies within participants, so the
    # residual df less one per participant; with few participants this keeps the tests from the z's liberality.
    df = max(1, base["n_obs"] - base["n_groups"] - (len(levels) - 1))
    coefs, pairs, omnibus = _fixed(fit, base["reference"], levels, d, nested=False, df=df)
    g, r = float(fit.cov_re.iloc[0, 0]), float(fit.scale)
    return base | {
        "coefficients": coefs, "pairs": pairs, "omnibus": omnibus,
        "participant_variance": _num(g), "residual_variance": _num(r), "icc": _num(g / (g + r)) if g + r > 0 else None,
        "converged": bool(fit.converged), "method": "REML", "warnings": caught,
    }  # fmt: skip


def per_task_nested(per_task: pd.DataFrame, order: Sequence[str], measure: str = "a_void") -> dict[str, Any]:
    """``measure ~ condition + (1 | participant_id) + (1 | participant_id:trial)`` on one row per task, REML."""
    d = per_task[[measure, "condition", "participant_id", "trial"]].dropna().rename(columns={measure: "y"})
    d = d.assign(trial=d["trial"].astype(int).astype(str))
    levels = [c for c in order if (d["condition"] == c).any()]
    n_trials = int(d[["participant_id", "trial"]].drop_duplicates().shape[0])
    base: dict[str, Any] = {
        "formula": f"{measure} ~ condition + (1 | participant_id) + (1 | participant_id:trial)",
        "unit": "task",
        "n_obs": int(len(d)),
        "reference": _reference(levels) if levels else None,
        "levels": {"participant_id": {"n": int(d["participant_id"].nunique())}, "participant_id:trial": {"n": n_trials}},
    }
    if len(levels) < 2 or base["levels"]["participant_id"]["n"] < 2 or n_trials >= len(d):
        return base | {"converged": False, "error": "needs two conditions, two participants and trials with more than one task"}
    try:
        fit, caught = _fit(d, levels, base["reference"], {"trial": "0 + C(trial)"})
    except (np.linalg.LinAlgError, ValueError) as e:
        return base | {"converged": False, "error": f"{type(e).__name__}: {e}"}
    # Condition varies between trials: the trial level's between-within df.
    df = max(1, n_trials - base["levels"]["participant_id"]["n"] - (len(levels) - 1))
    coefs, pairs, omnibus = _fixed(fit, base["reference"], levels, d, nested=True, df=df)
    base["levels"]["participant_id"]["variance"] = _num(fit.cov_re.iloc[0, 0])
    base["levels"]["participant_id:trial"]["variance"] = _num(fit.vcomp[0])
    return base | {
        "coefficients": coefs,
        "pairs": pairs,
        "omnibus": omnibus,
        "residual_variance": _num(fit.scale),
        "converged": bool(fit.converged),
        "method": "REML",
        "warnings": caught,
    }


def disagreements(paper: dict[str, Any], repeated: dict[str, Any], alpha: float = 0.05) -> list[str]:
    """Sentences naming each test where the paper's analysis and the repeated-measures one differ at ``alpha``.

    ``paper``: {"avoid": compare(...), "movement": compare(...), "bayes": summary, "mixed": per-task model};
    ``repeated``: this module's results plus ``bayes`` (the participant-level Bayesian summary).
    """
    out: list[str] = []

    def sig(p: Any) -> bool | None:
        return None if p is None else bool(p < alpha)

    for measure in ("avoid", "movement"):
        mine = repeated.get(measure, {})
        theirs = paper.get(measure, {})
        if "omnibus" in mine and theirs.get("anova", {}).get("p") is not None:
            a, b = sig(theirs["anova"]["p"]), sig(mine["omnibus"]["p"])
            if a != b and b is not None:
                out.append(
                    f"{measure}: the paper's ANOVA {'finds' if a else 'finds no'} a condition effect (p {theirs['anova']['p']:.3g}); "
                    f"the participant-level model {'does' if b else 'does not'} (p {mine['omnibus']['p']:.3g})"
                )
        tk = {(t["a"], t["b"]): t for t in theirs.get("tukey", [])}
        for pr in mine.get("pairs", []):
            t = tk.get((pr["a"], pr["b"]))
            if t is None or t["p_adj"] is None or pr["p_adj"] is None:
                continue
            if sig(t["p_adj"]) != sig(pr["p_adj"]):
                out.append(
                    f"{measure}, {pr['b']} vs {pr['a']}: Tukey p_adj {t['p_adj']:.3g}, participant-level Holm p_adj {pr['p_adj']:.3g}"
                )
    task = repeated.get("task", {})
    old = paper.get("mixed", {}).get("coefficients", {})
    for term, c in task.get("coefficients", {}).items():
        o = old.get(term)
        if term == "Intercept" or o is None or o["p"] is None or c["p"] is None:
            continue
        if sig(o["p"]) != sig(c["p"]):
            out.append(f"per-task a_void, {term} vs {task['reference']}: without the trial level p {o['p']:.3g}, with it p {c['p']:.3g}")
    for cond, s in repeated.get("bayes", {}).items():
        p0 = paper.get("bayes", {}).get(cond, {}).get("p_mu1_positive")
        p1 = s.get("p_mu1_positive")
        if p0 is not None and p1 is not None and (p0 >= 0.95) != (p1 >= 0.95):
            out.append(
                f"Bayes, {cond}: P(mu1 > 0) {p0:.3f} in the paper's model, {p1:.3f} with a participant level, trial order and each condition's spreads"
            )
    return out
