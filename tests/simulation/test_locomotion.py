"""`--locomotion keyboard|treadmill` and `--learning-rate` of the simulated experiment (docs/MODEL.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from experiments.simulation.simulate import drawn_participants, simulate_frames
from experiments.simulation.stability import stability, strong_flips

COUNTS = (1, 1)
CONDITIONS = ("psi=0.01", "RW")


def _app():  # type: ignore[no-untyped-def]
    from app.cli.main import app

    return app


def test_the_same_participants_walk_with_keys_or_on_a_treadmill() -> None:
    """The locomotion changes only the stride sway: every other drawn parameter is the same person's."""
    keys = drawn_participants(trials_per_condition=COUNTS, conditions=CONDITIONS, seed=3)
    mill = drawn_participants(trials_per_condition=COUNTS, conditions=CONDITIONS, seed=3, locomotion="treadmill")
    assert keys.keys() == mill.keys()
    for pid in keys:
        assert keys[pid].sway_amplitude_deg == 0.0 and mill[pid].sway_amplitude_deg > 0.0
        assert keys[pid].model_copy(update={"sway_amplitude_deg": mill[pid].sway_amplitude_deg}) == mill[pid]
    assert len({p.sway_amplitude_deg for p in mill.values()}) == len(mill)  # drawn per participant


def test_a_treadmill_trial_logs_a_swaying_body_yaw_and_the_meta_records_the_settings() -> None:
    runs = {
        loc: simulate_frames(trials_per_condition=COUNTS, conditions=CONDITIONS, seed=4, locomotion=loc, learning_rate=0.3)
        for loc in ("keyboard", "treadmill")
    }
    wobble = {}
    for loc, sim in runs.items():
        assert sim["meta"]["config"]["locomotion"] == loc and sim["meta"]["config"]["learning_rate"] == 0.3
        s = sim["samples"]
        walking = s["keys"].str.fullmatch("W").to_numpy()[1:]  # W alone: the keys do not turn it
        dyaw = np.abs(np.angle(np.exp(1j * np.diff(s["p_yaw"].to_numpy()))))
        wobble[loc] = float(dyaw[walking].mean())
    assert wobble["keyboard"] < 1e-9  # a held W alone never turns the keyboard avatar
    assert wobble["treadmill"] > 1e-3  # the stride turns the tracked body


def test_the_learning_rate_reaches_every_participant_and_bad_settings_are_refused() -> None:
    people = drawn_participants(trials_per_condition=COUNTS, conditions=CONDITIONS, seed=3, learning_rate=0.3)
    assert {p.learning_rate for p in people.values()} == {0.3}
    with pytest.raises(ValueError, match="locomotion must be keyboard or treadmill"):
        simulate_frames(trials_per_condition=COUNTS, conditions=CONDITIONS, seed=3, locomotion="walking")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="learning_rate"):
        drawn_participants(trials_per_condition=COUNTS, conditions=CONDITIONS, seed=3, learning_rate=1.5)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--locomotion", "walking"], "--locomotion must be keyboard or treadmill"),
        (["--learning-rate", "2"], "--learning-rate must lie in [0, 1]"),
        (["--learning-rate", "-0.1"], "--learning-rate must lie in [0, 1]"),
    ],
)
def test_the_cli_refuses_a_bad_locomotion_or_learning_rate_with_a_clear_message(tmp_path: Path, args: list[str], message: str) -> None:
    for command in (
        ["simulate", "experiment", "--out", str(tmp_path / "x")],
        ["simulate", "sweep", "--seeds", "1", "--out", str(tmp_path / "y")],
    ):
        res = CliRunner().invoke(_app(), [*command, *args])
        assert res.exit_code == 2, res.output
        assert message in res.output
        assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_strong_flips_count_swings_between_strongly_negative_and_strongly_positive() -> None:
    assert strong_flips(np.array([0.0, -0.6, -0.2, 0.3, 0.7, 0.9, 0.1, -0.8])) == 2
    assert strong_flips(np.array([0.4, -0.4, 0.45, -0.49])) == 0  # swings that stay in between do not count
    assert strong_flips(np.array([])) == 0


def test_stability_reports_saturation_and_flips_per_minute_per_trial_pooled_by_time() -> None:
    import pandas as pd

    n = 1200  # one minute
    a = np.where(np.arange(n) % 300 < 150, 1.0, -0.7)  # 7 strong flips, half the ticks at +1
    b = np.full(n, 0.2)
    s = pd.DataFrame(
        {"participant_id": ["p"] * (2 * n), "trial": [1] * n + [2] * n, "phase": "trial", "est_a": np.concatenate([a, b]), "est_c": 0.0}
    )
    got = stability(s)["est_a"]
    assert got["trials"] == 2 and got["minutes"] == pytest.approx(2.0)
    assert got["saturated"] == pytest.approx(0.25)
    assert got["flips_per_min"] == pytest.approx((7 + 0) / 2)
