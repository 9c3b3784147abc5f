"""`hai simulate figures`: Figs. 2, 8, 9 and simulation.json hold docs/MODEL.md by the model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from experiments.simulation.sim_figures import make_figures

CONDS = ["psi=0.001", "psi=0.005", "psi=0.01", "RW"]


@pytest.fixture(scope="module")
def figures(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("figs")
    make_figures(out)
    return out, json.loads((out / "simulation.json").read_text())


def test_files_and_shape(figures: tuple[Path, dict]) -> None:
    out, summary = figures
    for name in ["fig2_behaviour.png", "fig8_reject.png", "fig9_approach.png"]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / name).stat().st_size > 20_000
    assert set(summary) == {"reject", "approach"}
    assert list(summary["reject"]) == CONDS and list(summary["approach"]) == CONDS
    for cond in CONDS:
        assert set(summary["reject"][cond]) == {"a_void", "path_length", "runs", "panel_title", "robot_c_final"}
        assert set(summary["approach"][cond]) == {"a_void", "path_length", "runs", "panel_title"}
    assert summary["reject"]["RW"]["robot_c_final"] is None


def test_rejecting_participant_curves_more_with_lower_psi(figures: tuple[Path, dict]) -> None:
    rej = figures[1]["reject"]
    assert rej["psi=0.001"]["a_void"] > rej["psi=0.005"]["a_void"] > rej["psi=0.01"]["a_void"]
    # The robot with higher psi gives up sooner: its control ends lower.
    assert rej["psi=0.001"]["robot_c_final"] > rej["psi=0.005"]["robot_c_final"] > rej["psi=0.01"]["robot_c_final"]


def test_approaching_participant_walks_alike_with_any_model_robot_and_far_more_with_rw(figures: tuple[Path, dict]) -> None:
    app = figures[1]["approach"]
    model = [app[c]["path_length"] for c in CONDS[:3]]
    assert max(model) <= 1.15 * min(model)
    assert app["RW"]["path_length"] >= 1.5 * float(np.mean(model))


def _near(img: np.ndarray, hex_colour: str, tol: float = 0.12) -> np.ndarray:
    rgb = np.array([int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    return np.all(np.abs(img[..., :3] - rgb) < tol, axis=-1)


def test_each_scenario_panel_draws_both_paths_and_the_states(figures: tuple[Path, dict]) -> None:
    # Decoded, not just a PNG: four columns (one per condition), each with the participant's
    # blue and the robot's red in its field panel (top) and in its state panel (bottom,
    # except the random walker, which has no state to draw).
    from matplotlib.image import imread

    from experiments.simulation.sim_figures import P_COLOUR, R_COLOUR

    out, _ = figures
    for name in ["fig8_reject.png", "fig9_approach.png"]:
        img = imread(out / name)
        h, w = img.shape[:2]
        assert w > 3 * h / 2 and img[..., :3].std() > 0.05, name
        blue, red = _near(img, P_COLOUR), _near(img, R_COLOUR)
        split = int(0.57 * h)  # height ratios 1.35 : 1
        for col, cond in enumerate(CONDS):
            cols = slice(col * w // 4, (col + 1) * w // 4)
            assert blue[:split, cols].sum() > 150, (name, cond, "participant path")
            assert red[:split, cols].sum() > 30, (name, cond, "robot path")  # short when the robot holds still
            assert blue[split:, cols].sum() > 150, (name, cond, "participant state")
            assert (red[split:, cols].sum() > 150) == (cond != "RW"), (name, cond, "robot state")
    fig2 = imread(out / "fig2_behaviour.png")
    h, w = fig2.shape[:2]
    blue = _near(fig2, P_COLOUR)
    for i in range(3):
        for j in range(3):
            assert blue[i * h // 3 : (i + 1) * h // 3, j * w // 3 : (j + 1) * w // 3].sum() > 20, (
                i,
                j,
            )  # c = 0: A only turns (its start marker, arrows)


def test_the_figure_panels_say_what_simulation_json_says(figures: tuple[Path, dict]) -> None:
    """One source: each panel's caption is built from its json entry (the RW one is a mean over runs)."""
    for kind in ("reject", "approach"):
        for cond in CONDS:
            e = figures[1][kind][cond]
            assert f"a_void {e['a_void']:.3f}, path {e['path_length']:.2f} m" in e["panel_title"], (kind, cond)
            assert (f"mean of {e['runs']} runs" in e["panel_title"]) == (e["runs"] > 1)
    assert figures[1]["reject"]["RW"]["runs"] > 1


def test_scenario_figure_draws_the_given_captions(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.axes

    from experiments.simulation import sim_figures

    seen: list[str] = []
    real = matplotlib.axes.Axes.set_title
    monkeypatch.setattr(matplotlib.axes.Axes, "set_title", lambda ax, label, *a, **k: (seen.append(label), real(ax, label, *a, **k))[1])
    summary = sim_figures.make_figures(tmp_path, rw_runs=2)
    for kind in ("reject", "approach"):
        for cond in CONDS:
            assert summary[kind][cond]["panel_title"] in seen
