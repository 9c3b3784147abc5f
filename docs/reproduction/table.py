"""The locomotion tables of docs/reproduction/README.md, from the sweeps in sweeps/keyboard and
sweeps/treadmill (their per_seed.csv): each measure's median over seeds [min, max], and how
many seeds show each finding, with a Wilson 95 % interval.

    .venv/bin/python docs/reproduction/table.py           # rewrite the tables in README.md
    .venv/bin/python docs/reproduction/table.py --check   # exit 1 if README.md's are not what the sweeps give

The tables sit between the README's `<!-- sweep tables -->` and `<!-- end sweep tables -->`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
from statsmodels.stats.proportion import proportion_confint

HERE = Path(__file__).resolve().parent
README = HERE / "README.md"
SWEEPS = {"keyboard": HERE / "sweeps" / "keyboard", "treadmill": HERE / "sweeps" / "treadmill"}
CONDS = ("psi=0.001", "psi=0.005", "psi=0.01", "RW")
#: The paper's figures, beside ours: its means (SD) and its posterior P(beta1 > 0).
PAPER = {
    "a_void": ("a_void, paper M (SD)", ("0.29 (0.04)", "0.22 (0.06)", "0.21 (0.06)", "0.20 (0.08)")),
    "movement [m]": ("movement [m], paper M (SD)", ("6.15 (2.23)", "7.04 (1.73)", "7.51 (1.55)", "23.29 (12.24)")),
    "P(mu1 > 0)": ("P(beta1 > 0), paper", ("96.2 %", "71.9 %", "36.8 %", "76.9 %")),
}
START, END = "<!-- sweep tables -->", "<!-- end sweep tables -->"


def _spread(s: pd.Series, digits: int) -> str:
    return f"{s.median():.{digits}f} [{s.min():.{digits}f}, {s.max():.{digits}f}]"


def _findings(d: pd.DataFrame) -> dict[str, int]:
    out = {
        "H1: psi=0.001 has the highest a_void": 0,
        "H1: Tukey puts psi=0.001 above each other condition": 0,
        "graded, 0.001 > 0.005 > 0.01 > RW": 0,
        "H2: P(mu1 > 0) >= 0.95 for psi=0.001": 0,
        "H3: RW has the largest movement": 0,
    }
    for _, g in d.groupby("seed"):
        by = g.set_index("condition")
        m = by["avoid_mean"]
        others = by.drop(index="psi=0.001")
        hits = (
            m.idxmax() == "psi=0.001",
            bool(((others["avoid_tukey_diff_vs_lowest"] < 0) & (others["avoid_tukey_p_vs_lowest"] < 0.05)).all()),
            bool(m["psi=0.001"] > m["psi=0.005"] > m["psi=0.01"] > m["RW"]),
            bool(by.loc["psi=0.001", "p_mu1_positive"] >= 0.95),
            by["movement_mean"].idxmax() == "RW",
        )
        for key, hit in zip(out, hits):
            out[key] += int(hit)
    return out


def tables(sweeps: dict[str, Path] = SWEEPS) -> str:
    data = {k: pd.read_csv(p / "per_seed.csv") for k, p in sweeps.items()}
    lines = ["| measure | " + " | ".join(CONDS) + " |", "|---|---|---|---|---|"]
    for col, name, digits in (("avoid_mean", "a_void", 3), ("movement_mean", "movement [m]", 2), ("p_mu1_positive", "P(mu1 > 0)", 2)):
        for k, d in data.items():
            lines.append(f"| {name}, {k} | " + " | ".join(_spread(d.loc[d.condition == c, col], digits) for c in CONDS) + " |")
        label, values = PAPER[name]
        lines.append(f"| {label} | " + " | ".join(values) + " |")
    counts = {k: (_findings(d), d.seed.nunique()) for k, d in data.items()}
    lines += [
        "",
        "| finding | " + " | ".join(f"{k}: seeds of {n} [95 %]" for k, (_, n) in counts.items()) + " |",
        "|---|" + "---|" * len(counts),
    ]
    for key in next(iter(counts.values()))[0]:
        cells = []
        for hits, n in counts.values():
            lo, hi = proportion_confint(hits[key], n, method="wilson")
            cells.append(f"{hits[key]} [{100 * lo:.0f}, {100 * hi:.0f} %]")
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render(text: str, sweeps: dict[str, Path] = SWEEPS) -> str:
    if START not in text or END not in text:
        raise SystemExit(f"{README}: no {START} ... {END} block")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{START}\n{tables(sweeps)}{END}{tail}"


def main(argv: list[str]) -> int:
    text = README.read_text(encoding="utf-8")
    new = render(text)
    if argv[:1] == ["--check"]:
        if new != text:
            print(f"{README} is stale: run .venv/bin/python docs/reproduction/table.py", file=sys.stderr)
            return 1
        return 0
    README.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
