"""`hai analyze --fits`: the fitted participant parameters per condition in the report."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from experiments.analysis.analyze import run_analysis
from experiments.data.schema import InputError


def test_analyze_report_gets_the_fitted_parameters(small_export: Path, tmp_path: Path) -> None:
    fits = pd.DataFrame({
        "participant_id": ["P001", "P002", "P003"], "trial": [1, 1, 1], "condition": ["psi=0.001", "psi=0.001", "RW"],
        "psi": [-0.01, -0.03, -0.02], "psi_lo90": [-0.02, -0.05, -0.04], "psi_hi90": [0.0, -0.01, 0.0],
        "c0": [0.2, 0.4, -0.5], "c0_lo90": [0.0, 0.1, -0.9], "c0_hi90": [0.5, 0.6, -0.1],
    })  # fmt: skip
    path = tmp_path / "fits.csv"
    fits.to_csv(path, index=False)
    r = run_analysis(small_export, tmp_path / "out", chains=1, iter=60, warmup=30, seed=1, fits=path)
    got = r["fits"]["by_condition"]
    assert got["psi=0.001"]["n"] == 2 and got["psi=0.001"]["psi_mean"] == pytest.approx(-0.02)
    assert got["RW"]["c0_mean"] == pytest.approx(-0.5) and got["RW"]["c0_sd"] is None
    assert math.isclose(got["psi=0.001"]["c0_width90"], 0.5)
    text = (tmp_path / "out" / "report.html").read_text()
    assert "Fitted participant parameters" in text and "-0.0200" in text
    with pytest.raises(InputError, match="missing column"):
        fits.drop(columns="c0_hi90").to_csv(path, index=False)
        run_analysis(small_export, tmp_path / "out2", chains=1, iter=20, warmup=10, fits=path)
