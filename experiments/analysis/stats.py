"""Frequentist statistics of docs/DATA.md, Statistics: one-way ANOVA, Tukey HSD, a linear mixed model."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
import scipy.stats

from experiments.data.schema import RW


def _num(x: float) -> float | None:
    """JSON-friendly: NaN and inf become None."""
    x = float(x)
    return x if math.isfinite(x) else None


def by_condition(groups: Mapping[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """n, mean and sample SD (ddof=1) per condition."""
    out = {}
    for cond, v in groups.items():
        v = np.asarray(v, dtype=float)
        out[cond] = {
            "n": int(v.size),
            "mean": _num(v.mean()) if v.size else None,
            "sd": _num(v.std(ddof=1)) if v.size > 1 else None,
        }
    return out


def anova(groups: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """One-way between-group ANOVA with Cohen's f = sqrt(eta^2 / (1 - eta^2)).

    For a one-way design eta^2 / (1 - eta^2) = F * df_between / df_within, which is what is
    computed (identical to the sums of squares, and defined whenever F is).
    """
    samples = [np.asarray(v, dtype=float) for v in groups.values() if len(v)]
    k = len(samples)
    n = sum(s.size for s in samples)
    df_b, df_w = k - 1, n - k
    empty: dict[str, Any] = {"F": None, "df_between": df_b, "df_within": df_w, "p": None, "cohens_f": None, "eta_sq": None}
    if k < 2 or df_w < 1:
        return empty | {"note": "needs at least two conditions and more trials than conditions"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # constant input warnings: F is then NaN, reported as None
        res = scipy.stats.f_oneway(*samples)
    F = float(res.statistic)
    if not math.isfinite(F):
        return empty | {"note": "F is undefined (no variance within conditions)"}
    ratio = F * df_b / df_w
    return {
        "F": F,
        "df_between": df_b,
        "df_within": df_w,
        "p": _num(res.pvalue),
        "cohens_f": math.sqrt(ratio),
        "eta_sq": ratio / (1 + ratio),
    }


def tukey(groups: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    """Tukey HSD for all pairs (a before b in the given order), diff = mean(b) - mean(a)."""
    names = [c for c, v in groups.items() if len(v) >= 2]
    if len(names) < 2:
        return []
    samples = [np.asarray(groups[c], dtype=float) for c in names]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no variance within groups: p is NaN, reported as None
        res = scipy.stats.tukey_hsd(*samples)
    ci = res.confidence_interval(confidence_level=0.95)
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            # scipy's statistic[i, j] is mean(i) - mean(j); we report mean(b) - mean(a).
            out.append(
                {
                    "a": names[i],
                    "b": names[j],
                    "diff": float(res.statistic[j, i]),
                    "p_adj": _num(res.pvalue[j, i]),
                    "ci_low": _num(ci.low[j, i]),
                    "ci_high": _num(ci.high[j, i]),
                }
            )
    return out


def compare(values: pd.Series, conditions: pd.Series, order: Sequence[str]) -> dict[str, Any]:
    """ANOVA, Tukey and per-condition summaries of one per-trial measure (NaNs dropped)."""
    ok = values.notna()
    groups = {c: values[ok & (conditions == c)].to_numpy(dtype=float) for c in order}
    groups = {c: v for c, v in groups.items() if v.size}
    return {"anova": anova(groups), "tukey": tukey(groups), "by_condition": by_condition(groups)}


def mixed_model(per_task: pd.DataFrame, order: Sequence[str], measure: str = "a_void") -> dict[str, Any]:
    """Linear mixed model measure ~ condition + (1 | participant), REML (statsmodels).

    The reference level is RW (the control condition) when present, else the first
    condition; each coefficient is that condition's difference from the reference.
    """
    import statsmodels.formula.api as smf

    d = per_task[[measure, "condition", "participant_id"]].dropna().rename(columns={measure: "y"})
    levels = [c for c in order if (d["condition"] == c).any()]
    ref = RW if RW in levels else (levels[0] if levels else None)
    base: dict[str, Any] = {
        "formula": f"{measure} ~ condition + (1 | participant_id)",
        "reference": ref,
        "n_obs": int(len(d)),
        "n_groups": int(d["participant_id"].nunique()),
    }
    if len(levels) < 2 or base["n_groups"] < 2:
        return base | {"converged": False, "error": "needs at least two conditions and two participants"}
    d = d.assign(cond=pd.Categorical(d["condition"], categories=[ref] + [c for c in levels if c != ref]))
    caught: list[str] = []
    try:
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            fit = smf.mixedlm("y ~ cond", d, groups=d["participant_id"]).fit(reml=True)
            caught = sorted({str(x.message).splitlines()[0] for x in w})
    except (np.linalg.LinAlgError, ValueError) as e:
        return base | {"converged": False, "error": f"{type(e).__name__}: {e}"}
    ci = fit.conf_int()
    coefs = {}
    for name in fit.fe_params.index:
        label = "Intercept" if name == "Intercept" else name.replace("cond[T.", "").rstrip("]")
        coefs[label] = {
            "estimate": float(fit.fe_params[name]),
            "se": _num(fit.bse_fe[name]),
            "p": _num(fit.pvalues[name]),
            "ci_low": _num(ci.loc[name, 0]),
            "ci_high": _num(ci.loc[name, 1]),
        }
    return base | {
        "coefficients": coefs,
        "group_variance": _num(fit.cov_re.iloc[0, 0]),
        "residual_variance": _num(fit.scale),
        "converged": bool(fit.converged),
        "method": "REML",
        "warnings": caught,
    }
