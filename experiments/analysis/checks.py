"""What a reader of a report must see before its numbers: warnings and provenance.

`warnings` turns the sampler's diagnostics and the data's quality counts into sentences
(results.json's ``warnings``, a box at the top of report.html); `provenance` records
what produced the results (command line, platform, library versions).
"""

from __future__ import annotations

import platform
import shlex
import sys
from importlib import metadata
from typing import Any

import pandas as pd

#: Thresholds of the Stan / ArviZ conventions (Vehtari et al. 2021, "Rank-normalization,
#: folding, and localization: an improved R-hat"): R-hat above 1.01 or a bulk ESS below
#: 100 per chain means the chains have not mixed well enough to trust the summaries.
RHAT_MAX = 1.01
ESS_PER_CHAIN_MIN = 100

#: The libraries whose versions can move an analysis's numbers.
LIBRARIES = (
    "hai-consideration",
    "numpy",
    "scipy",
    "pandas",
    "statsmodels",
    "pingouin",
    "pymc",
    "pytensor",
    "arviz",
    "nutpie",
    "matplotlib",
)


def warnings(mcmc: dict[str, Any], inclusion: dict[str, Any], trials: pd.DataFrame) -> list[dict[str, str]]:
    """Each problem as {"kind", "message"}; empty when there is nothing to warn about."""
    out: list[dict[str, str]] = []
    div = mcmc.get("divergences")
    if div:
        out.append({"kind": "divergences", "message": (
            f"{div} divergent transitions in the Bayesian model's sampler (of {mcmc['draws']} draws): its posterior "
            "may be biased. Rerun with more warm-up (--warmup) and check the R-hat column; treat P(mu1 > 0) with care.")})  # fmt: skip
    rhat = mcmc.get("rhat_max")
    if rhat is not None and rhat > RHAT_MAX:
        out.append(
            {
                "kind": "rhat",
                "message": f"R-hat up to {rhat:.3f} (> {RHAT_MAX}): the chains disagree; run longer (--iter) before reading the posterior.",
            }
        )
    ess = mcmc.get("ess_bulk_min")
    if ess is not None and ess < ESS_PER_CHAIN_MIN * mcmc["chains"]:
        out.append(
            {
                "kind": "ess",
                "message": f"bulk ESS down to {ess:.0f} (< {ESS_PER_CHAIN_MIN} per chain): the posterior summaries are noisy; run longer (--iter).",
            }
        )
    missed = int(trials["missed_ticks"].sum()) if "missed_ticks" in trials else 0
    if missed:
        n = int((trials["missed_ticks"] > 0).sum())
        out.append({"kind": "missed_ticks", "message": (
            f"{missed} missed 50 ms ticks in {n} trial(s): the server fell behind and the log has gaps there "
            "(trials.csv missed_ticks; docs/RUNNING_A_STUDY.md).")})  # fmt: skip
    k = inclusion.get("n_tasks_interrupted", 0)
    if k:
        fate = (
            "left out (--exclude-interrupted)"
            if inclusion.get("exclude_interrupted")
            else "kept in the analysis (--exclude-interrupted leaves them out)"
        )
        out.append(
            {"kind": "interrupted", "message": f"{k} task(s) were interrupted by a pause (the robot restarted at home); they are {fate}."}
        )
    n_not_done = inclusion.get("n_trials_not_done", 0)
    if n_not_done:
        out.append(
            {"kind": "trials_not_done", "message": f"{n_not_done} trial(s) were aborted or still running at export and are left out."}
        )
    return out


def provenance(command: str | None = None) -> dict[str, Any]:
    """The command line, Python, platform and library versions of this run."""
    versions = {}
    for lib in LIBRARIES:
        try:
            versions[lib] = metadata.version(lib)
        except metadata.PackageNotFoundError:
            versions[lib] = None
    return {
        "command": command if command is not None else shlex.join([sys.argv[0].rsplit("/", 1)[-1], *sys.argv[1:]]),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
    }
