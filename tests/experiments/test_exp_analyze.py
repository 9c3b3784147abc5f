"""A whole `hai analyze` run on a small synthetic export (few MCMC iterations)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from experiments.analyze import run_analysis
from experiments.cli_analyze import register

CONDS = ["psi=0.001", "psi=0.005", "psi=0.01", "RW"]
ANOVA_KEYS = {"F", "df_between", "df_within", "p", "cohens_f"}
BAYES_KEYS = {
    "p_mu1_positive", "mu1_mean", "mu1_q025", "mu1_q10", "mu1_q90", "mu1_q975",
    "mu0_mean", "mu0_q025", "mu0_q10", "mu0_q90", "mu0_q975", "rhat_max", "ess_min",
}  # fmt: skip


@pytest.fixture(scope="module")
def analysed(small_export: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    app = typer.Typer()

    @app.callback()
    def root() -> None:
        """Stands in for the root `hai` app."""

    register(app)
    out = tmp_path_factory.mktemp("analysis") / "out"
    args = ["analyze", str(small_export), "--out", str(out), "--chains", "2", "--iter", "400", "--warmup", "200", "--seed", "3"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output + res.stderr
    assert "P(mu1 > 0 | psi=0.001)" in res.output
    return out


def _check_measure(block: dict) -> None:
    assert ANOVA_KEYS <= set(block["anova"])
    assert (block["anova"]["df_between"], block["anova"]["df_within"]) == (3, 8)
    assert list(block["by_condition"]) == CONDS
    for s in block["by_condition"].values():
        assert set(s) == {"n", "mean", "sd"} and s["n"] == 3
    assert len(block["tukey"]) == 6
    for t in block["tukey"]:
        assert {"a", "b", "diff", "p_adj"} <= set(t)
        m = block["by_condition"]
        assert t["diff"] == pytest.approx(m[t["b"]]["mean"] - m[t["a"]]["mean"])


def test_results_json_has_the_spec_shape(analysed: Path) -> None:
    r = json.loads((analysed / "results.json").read_text())
    _check_measure(r["avoid"])
    _check_measure(r["movement"])
    assert list(r["bayes"]) == CONDS
    for b in r["bayes"].values():
        assert BAYES_KEYS <= set(b)
        assert 0.0 <= b["p_mu1_positive"] <= 1.0
        assert b["mu1_q025"] <= b["mu1_q10"] <= b["mu1_q90"] <= b["mu1_q975"]
    assert {"chains": 2, "iter": 400, "warmup": 200, "draws": 400}.items() <= r["mcmc"].items()
    assert r["mixed"]["n_groups"] == 4 and "coefficients" in r["mixed"]
    assert r["inclusion"]["n_tasks_interrupted"] == 1 and not r["inclusion"]["exclude_interrupted"]
    assert r["inclusion"]["n_pole_tasks"] == 12 * 8 and r["inclusion"]["n_object_tasks"] == 12 * 2
    assert r["timing"]["total_seconds"] > r["timing"]["bayes_seconds"] > 0


def test_the_synthetic_effect_is_found(analysed: Path) -> None:
    # exp_synth bends psi=0.001 walks most and sends the random walker's participant farthest.
    r = json.loads((analysed / "results.json").read_text())
    av = {c: r["avoid"]["by_condition"][c]["mean"] for c in CONDS}
    mv = {c: r["movement"]["by_condition"][c]["mean"] for c in CONDS}
    assert max(av, key=av.get) == "psi=0.001"
    assert max(mv, key=mv.get) == "RW"


def test_report_has_inline_figures_tables_and_counts(analysed: Path) -> None:
    html = (analysed / "report.html").read_text()
    assert html.count('src="data:image/png;base64,') == 5
    assert "interrupted tasks" in html and "paper" in html
    assert "96.2 %" in html  # the paper's P(beta1 > 0) beside ours
    assert "Analysis wall time" in html
    assert sorted(p.name for p in (analysed / "figures").iterdir()) == [
        "avoid.png", "avoid_index.png", "movement.png", "posterior.png", "trajectories.png",
    ]  # fmt: skip


def test_exclude_interrupted_leaves_the_paused_task_out_but_counts_it(small_export: Path, tmp_path: Path) -> None:
    r = run_analysis(small_export, tmp_path / "out", chains=1, iter=150, warmup=75, seed=1, exclude_interrupted=True)
    inc = r["inclusion"]
    assert inc["exclude_interrupted"] and inc["n_tasks_interrupted"] == 1 and inc["n_pole_interrupted"] == 1
    assert inc["n_pole_tasks"] == 12 * 8 - 1
    assert r["mixed"]["n_obs"] == 12 * 8 - 1
    assert json.loads((tmp_path / "out" / "results.json").read_text())["inclusion"] == inc
