"""docs/reproduction/README.md's locomotion tables are what docs/reproduction/table.py makes from the sweeps there."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from doc_script import load

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "docs" / "reproduction"


def _table():
    return load(FOLDER / "table.py", "repro_table")


def test_the_readmes_tables_are_up_to_date_with_the_sweeps() -> None:
    text = (FOLDER / "README.md").read_text()
    assert text == _table().render(text), "docs/reproduction/README.md is stale: run .venv/bin/python docs/reproduction/table.py"


def _seed(seed: int, avoid: dict[str, float], movement_rw: float, p_lowest: float) -> list[dict]:
    rows = []
    for c, a in avoid.items():
        rows.append({
            "seed": seed, "condition": c, "avoid_mean": a, "movement_mean": movement_rw if c == "RW" else 5.0,
            "p_mu1_positive": p_lowest if c == "psi=0.001" else 0.5,
            "avoid_tukey_diff_vs_lowest": -0.05 if c != "psi=0.001" else None, "avoid_tukey_p_vs_lowest": 0.01 if seed == 1 else 0.2,
        })  # fmt: skip
    return rows


def test_findings_are_counted_per_seed_with_an_interval(tmp_path: Path) -> None:
    graded = {"psi=0.001": 0.3, "psi=0.005": 0.2, "psi=0.01": 0.1, "RW": 0.05}
    flat = {"psi=0.001": 0.1, "psi=0.005": 0.2, "psi=0.01": 0.1, "RW": 0.05}
    rows = _seed(1, graded, 9.0, 0.97) + _seed(2, graded, 4.0, 0.5) + _seed(3, flat, 9.0, 0.5)
    for name in ("keyboard", "treadmill"):
        (tmp_path / name).mkdir()
        pd.DataFrame(rows).to_csv(tmp_path / name / "per_seed.csv", index=False)
    out = _table().tables({"keyboard": tmp_path / "keyboard", "treadmill": tmp_path / "treadmill"})
    line = {row.split(" | ")[0].lstrip("| "): row for row in out.splitlines()}
    assert line["H1: psi=0.001 has the highest a_void"].count("| 2 [") == 2  # seeds 1 and 2
    assert "| 1 [" in line["H1: Tukey puts psi=0.001 above each other condition"]  # seed 1 alone
    assert "| 1 [" in line["H2: P(mu1 > 0) >= 0.95 for psi=0.001"] and "| 2 [" in line["H3: RW has the largest movement"]
    assert "2 [21, 94 %]" in line["graded, 0.001 > 0.005 > 0.01 > RW"]  # Wilson's 95 % for 2 of 3
    assert "0.300 [0.100, 0.300]" in line["a_void, keyboard"]  # median [min, max] over the seeds
