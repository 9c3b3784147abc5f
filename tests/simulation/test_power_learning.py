"""`hai simulate power --learning-rate`: the learning participant of docs/MODEL.md runs in the power analysis."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from experiments.simulation.power import PowerConfig, simulate_design


def _app():  # type: ignore[no-untyped-def]
    from app.cli.main import app

    return app


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--learning-rate", "0,1.5"], "--learning-rate: rates in [0, 1]"),
        (["--learning-rate", "-0.1"], "--learning-rate: rates in [0, 1]"),
        (["--learning-rate", "0.1,x"], "--learning-rate must be numbers in [0, 1] separated by commas"),
        (["--learning-rate", "0.3,0.3"], "--learning-rate lists a rate twice"),
        (["--learning-rate", ","], "--learning-rate: rates in [0, 1]"),
        (["--locomotion", "walking"], "--locomotion must be keyboard or treadmill"),
    ],
)
def test_power_refuses_bad_learning_rates_and_locomotion_before_simulating(tmp_path: Path, args: list[str], message: str) -> None:
    out = tmp_path / "p"
    r = CliRunner().invoke(_app(), ["simulate", "power", "--participants", "3", "--seeds", "1", "--out", str(out), *args])
    assert r.exit_code == 2 and message in r.output
    assert not out.exists()  # refused before anything was written


@pytest.mark.slow
def test_a_learning_rate_changes_the_simulated_participants_and_the_same_rate_repeats() -> None:
    cfg = PowerConfig(participants=(3,))
    runs = {rate: simulate_design(3, 5, cfg, rate) for rate in (0.0, 0.5)}
    again = simulate_design(3, 5, cfg, 0.5)
    assert {rate: sim["meta"]["config"]["learning_rate"] for rate, sim in runs.items()} == {0.0: 0.0, 0.5: 0.5}
    cols = ["px", "py", "p_yaw"]
    pd.testing.assert_frame_equal(runs[0.5]["samples"][cols], again["samples"][cols])
    # The same people, targets and robots: only the learning differs, and it moves the paths.
    first, learnt = runs[0.0]["samples"], runs[0.5]["samples"]
    assert not (len(first) == len(learnt) and (first[cols].to_numpy() == learnt[cols].to_numpy()).all())


def test_the_summary_has_one_design_per_rate_and_participants() -> None:
    from experiments.simulation.power import summarise

    cfg = PowerConfig(participants=(10, 20), learning_rates=(0.0, 0.5))
    runs = [{"participants": p, "learning_rate": r, "seed": s, "avoid_sd_within": 0.05, "movement_sd_within": 2.0, "mu1_sd": 0.01,
             "detect": {"h1_anova": True, "h1_tukey": s == 1, "h1_mixed": False, "h2": r > 0 and s == 2, "h3": True}}
            for p in (10, 20) for r in (0.0, 0.5) for s in (1, 2)]  # fmt: skip
    got = summarise(runs, cfg)
    assert [(d["participants"], d["learning_rate"], d["seeds"]) for d in got["designs"]] == [
        (10, 0.0, 2),
        (20, 0.0, 2),
        (10, 0.5, 2),
        (20, 0.5, 2),
    ]
    assert [d["h2"]["detected"] for d in got["designs"]] == [0, 0, 1, 1]
    assert all(d["h1_tukey"]["power"] == 0.5 for d in got["designs"])


@pytest.mark.slow
@pytest.mark.timeout(900)  # a minute on a quiet machine; the shared one gave it a tenth of a core
def test_power_runs_the_learning_participants(tmp_path: Path) -> None:
    # One run (3 participants, 8 trials, the Bayesian model with a short sampler).
    out = tmp_path / "p"
    r = CliRunner().invoke(_app(), ["simulate", "power", "--participants", "3", "--seeds", "1", "--learning-rate", "0.5",
                                    "--chains", "1", "--iter", "200", "--warmup", "100", "--out", str(out), "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output.strip().splitlines()[-1])
    assert [(d["participants"], d["learning_rate"], d["seeds"]) for d in summary["designs"]] == [(3, 0.5, 1)]
    d = summary["designs"][0]
    assert all(d[h]["detected"] in (0, 1) and d[h]["low"] <= d[h]["power"] <= d[h]["high"] for h in summary["hypotheses"])
    assert [p.name for p in (out / "runs").iterdir()] == ["p003-lr0.500-seed0001.json"]
    assert json.loads((out / "runs" / "p003-lr0.500-seed0001.json").read_text())["learning_rate"] == 0.5
    assert json.loads((out / "settings.json").read_text())["learning_rates"] == [0.5]
    assert (out / "power.png").stat().st_size > 1000
