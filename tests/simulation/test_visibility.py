"""The 90 deg field of view against an all-seeing participant (`hai bench perception --visibility`)."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest
from typer.testing import CliRunner

from experiments.simulation.perception import visibility_effect, visibility_summary


def test_the_summary_pairs_the_two_views_by_seed() -> None:
    # Seed 2 raises both views by the same amount: paired, the difference has no spread.
    rows = [
        {"seed": s, "view": v, "condition": "RW", "a_void": base + s / 10, "movement": 5.0 + s, "in_view": 0.5 if v == "fov90" else 1.0}
        for s in (1, 2, 3)
        for v, base in (("fov90", 0.2), ("all", 0.1))
    ]
    got = visibility_summary(pd.DataFrame(rows))["conditions"]["RW"]
    d = got["a_void_fov90_minus_all"]
    assert d["mean"] == pytest.approx(0.1) and d["low"] == pytest.approx(0.1) and d["high"] == pytest.approx(0.1)
    assert got["a_void"]["fov90"]["mean"] == pytest.approx(0.4) and got["a_void"]["fov90"]["low"] < 0.4
    assert got["movement_fov90_minus_all"]["mean"] == 0.0 and got["in_view"]["all"]["mean"] == 1.0


@pytest.mark.slow
def test_an_all_seeing_participant_always_has_the_robot_in_view_and_the_same_trials_run_in_both_views() -> None:
    df = visibility_effect(seeds=(1, 2), conditions=("psi=0.01", "RW"))
    assert len(df) == 2 * 2 * 2 and set(df["view"]) == {"fov90", "all"}
    assert (df.loc[df["view"] == "all", "in_view"] == 1.0).all() and (df.loc[df["view"] == "fov90", "in_view"] < 1.0).all()
    from app.cli.main import app

    r = CliRunner().invoke(app, ["bench", "perception", "--visibility", "--seeds", "1,2", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output.strip().splitlines()[-1])
    assert out["seeds"] == [1, 2] and set(out["conditions"]) == {"psi=0.001", "psi=0.005", "psi=0.01", "RW"}
    assert all(not math.isnan(c["a_void_fov90_minus_all"]["low"]) for c in out["conditions"].values())


def test_sources_and_visibility_are_refused_together() -> None:
    from app.cli.main import app

    r = CliRunner().invoke(app, ["bench", "perception", "--visibility", "--sources"])
    assert r.exit_code == 2 and "--sources and --visibility" in r.output
