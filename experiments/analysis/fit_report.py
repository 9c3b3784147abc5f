"""`hai analyze --fits OUT/fits.csv`: the fitted participant parameters per condition in the report."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import pandas as pd

from experiments.data.schema import InputError

NEEDED = ("participant_id", "trial", "condition", "psi", "psi_lo90", "psi_hi90", "c0", "c0_lo90", "c0_hi90")


def read_fits(path: str | Path) -> pd.DataFrame:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--fits {p}: no such file (write it with `hai fit EXPORT --out DIR`)")
    try:
        df = pd.read_csv(p)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise InputError(f"--fits {p}: not a CSV file ({e})") from None
    missing = [c for c in NEEDED if c not in df.columns]
    if missing:
        raise InputError(f"--fits {p}: missing column(s) {', '.join(missing)}")
    return df


def by_condition(fits: pd.DataFrame, order: list[str]) -> dict[str, Any]:
    """Per condition: trials fitted, mean and SD of the estimates, median 90 % interval width."""
    out: dict[str, Any] = {}
    ok = fits.dropna(subset=["psi", "c0"])
    for cond in [c for c in order if c in set(ok["condition"])] + sorted(set(ok["condition"]) - set(order)):
        g = ok[ok["condition"] == cond]
        out[cond] = {
            "n": int(len(g)),
            "psi_mean": float(g["psi"].mean()),
            "psi_sd": float(g["psi"].std(ddof=1)) if len(g) > 1 else None,
            "psi_width90": float((g["psi_hi90"] - g["psi_lo90"]).median()),
            "c0_mean": float(g["c0"].mean()),
            "c0_sd": float(g["c0"].std(ddof=1)) if len(g) > 1 else None,
            "c0_width90": float((g["c0_hi90"] - g["c0_lo90"]).median()),
        }
    return {"by_condition": out, "n_not_fitted": int(len(fits) - len(ok))}


def section(summary: dict[str, Any]) -> str:
    def f(x: Any, d: int = 4) -> str:
        return "–" if x is None else f"{x:.{d}f}"

    rows = "".join(
        f"<tr><td>{html.escape(c)}</td><td>{s['n']}</td><td>{f(s['psi_mean'])}</td><td>{f(s['psi_sd'])}</td><td>{f(s['psi_width90'])}</td>"
        f"<td>{f(s['c0_mean'], 3)}</td><td>{f(s['c0_sd'], 3)}</td><td>{f(s['c0_width90'], 3)}</td></tr>"
        for c, s in summary["by_condition"].items()
    )
    return (
        '<section id="fits"><h2>Fitted participant parameters (hai fit, docs/FIT.md)</h2>'
        "<p class='note'>Each trial's participant baseline c0 and consideration psi (per tick), fitted from their path "
        "under the simulated participant's model; a0 does not enter a keyboard participant's motion and is not fitted. "
        "psi is barely identifiable from one trial (docs/FIT.md): read its column with its interval width. "
        f"Trials not fitted: {summary['n_not_fitted']}.</p>"
        "<table><tr><th>condition</th><th>trials</th><th>psi mean</th><th>psi SD</th><th>median 90 % width</th>"
        f"<th>c0 mean</th><th>c0 SD</th><th>median 90 % width</th></tr>{rows}</table></section>"
    )
