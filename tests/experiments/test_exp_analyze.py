"""A whole `hai analyze` run on a small synthetic export (few MCMC iterations)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from app.cli.analyze import register
from experiments.analysis.analyze import run_analysis
from experiments.data.export import read_export, write_export
from experiments.data.instruments import bundled
from experiments.data.navigation import TASK_METRICS
from experiments.data.schema import QUESTIONNAIRE_COLUMNS, InputError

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
    args = ["analyze", str(small_export), "--out", str(out), "--chains", "2", "--iter", "400", "--warmup", "200", "--seed", "3",
            "--metrics", "min_distance,share_personal"]  # fmt: skip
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
    rm = r["repeated"]
    assert rm["avoid"]["n_groups"] == 4 and rm["avoid"]["n_obs"] == 12 and "coefficients" in rm["avoid"]
    assert rm["task"]["levels"]["participant_id"]["n"] == 4 and rm["task"]["levels"]["participant_id:trial"]["n"] == 12
    assert list(rm["bayes"]) == CONDS and rm["bayes_mcmc"]["sigma_p_mean"] > 0 and "order" in rm["bayes_mcmc"]["gamma_mean"]
    assert isinstance(rm["disagreements"], list)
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
    assert (
        'id="repeated"' in html and "participant:trial levels" in html and "the paper&#x27;s ANOVA and Tukey HSD" in html
    )  # a heading's text is escaped
    assert sorted(p.name for p in (analysed / "figures").iterdir()) == [
        "avoid.png",
        "avoid_index.png",
        "movement.png",
        "posterior.png",
        "trajectories.png",
    ]


def test_exclude_interrupted_leaves_the_paused_task_out_but_counts_it(small_export: Path, tmp_path: Path) -> None:
    r = run_analysis(small_export, tmp_path / "out", chains=1, iter=150, warmup=75, seed=1, exclude_interrupted=True)
    inc = r["inclusion"]
    assert inc["exclude_interrupted"] and inc["n_tasks_interrupted"] == 1 and inc["n_pole_interrupted"] == 1
    assert inc["n_pole_tasks"] == 12 * 8 - 1
    assert r["mixed"]["n_obs"] == 12 * 8 - 1
    assert json.loads((tmp_path / "out" / "results.json").read_text())["inclusion"] == inc


def test_navigation_metrics_get_a_table_and_the_selected_ones_a_voids_tests(analysed: Path) -> None:
    r = json.loads((analysed / "results.json").read_text())
    nav = r["navigation"]
    assert nav["selected"] == ["min_distance", "share_personal"] and list(nav["tests"]) == nav["selected"]
    assert set(nav["by_condition"]) == set(TASK_METRICS)
    assert list(nav["by_condition"]["min_distance"]) == CONDS and nav["units"]["min_distance"] == "m"
    for m in nav["selected"]:
        _check_measure(nav["tests"][m])
        mx = nav["tests"][m]["mixed"]
        assert mx["formula"] == f"{m} ~ condition + (1 | participant_id)" and mx["n_obs"] == 12 * 10 and "coefficients" in mx
    # The same per-trial means as recomputing them from tasks_analysed.csv.
    t = pd.read_csv(analysed / "tasks_analysed.csv")
    per_trial = t.groupby(["participant_id", "trial"]).agg(cond=("condition", "first"), v=("min_distance", "mean"))
    for c in CONDS:
        v = per_trial.loc[per_trial["cond"] == c, "v"]
        assert nav["by_condition"]["min_distance"][c]["mean"] == pytest.approx(v.mean())
        assert nav["tests"]["min_distance"]["by_condition"][c]["mean"] == pytest.approx(v.mean())
    html = (analysed / "report.html").read_text()
    assert (
        'id="navigation"' in html
        and "min_distance (per-trial mean)" in html
        and "Mixed model of per-task <code>share_personal</code>" in html
    )
    assert {"min_distance", "p_speed_mean", "r_heading_change"} <= set(pd.read_csv(analysed / "per_trial.csv").columns)


def test_an_unknown_metric_is_refused_before_anything_is_written(small_export: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unknown metric.*min_dist.*known: all, min_distance"):
        run_analysis(small_export, tmp_path / "out", chains=1, iter=20, warmup=10, metrics="min_dist")
    assert not (tmp_path / "out").exists()


def test_questionnaire_subscales_and_alpha_in_the_report(export_copy: Path, tmp_path: Path) -> None:
    e = read_export(export_copy)
    rng = np.random.default_rng(2)
    gs = bundled()["godspeed"]
    rows = []
    for pid, trial, cond in e.trials[["participant_id", "trial", "condition"]].itertuples(index=False, name=None):
        level = rng.normal(3, 1)
        rows += [(pid, trial, cond, i.id, str(int(np.clip(round(level + rng.normal(0, 0.7)), 1, 5)))) for i in gs.items()]
    q = pd.DataFrame(rows, columns=list(QUESTIONNAIRE_COLUMNS))
    src = write_export(
        tmp_path / "with_q", samples=e.samples, trials=e.trials, participants=e.participants, questionnaire=q, meta=e.meta.model_dump()
    )
    r = run_analysis(src, tmp_path / "out", chains=1, iter=60, warmup=30, seed=1)
    qres = r["questionnaire"]
    assert qres["instruments"] == ["godspeed"] and qres["n_submissions"] == 12
    assert set(qres["subscales"]) == {s.id for s in gs.subscales}
    like = qres["reliability"]["godspeed_likeability"]
    assert like["n"] == 12 and like["k"] == 5 and like["alpha"] is not None and "n = 12 < 30" in like["warning"]
    html = (tmp_path / "out" / "report.html").read_text()
    assert 'id="questionnaire"' in html and "godspeed_likeability" in html and "n = 12 &lt; 30" in html


def test_warnings_and_provenance_in_results_and_report(analysed: Path) -> None:
    """The synthetic export has one interrupted task, and 2 x 200 draws are too few for a
    converged, precise posterior: each is warned about."""
    from experiments.analysis.checks import ESS_PER_CHAIN_MIN, RHAT_MAX

    r = json.loads((analysed / "results.json").read_text())
    kinds = {w["kind"] for w in r["warnings"]}
    mc = r["mcmc"]
    low_ess, high_rhat = mc["ess_bulk_min"] < ESS_PER_CHAIN_MIN * mc["chains"], mc["rhat_max"] > RHAT_MAX
    assert low_ess or high_rhat, mc  # what the short run is for
    assert "interrupted" in kinds and ("ess" in kinds) == low_ess and ("rhat" in kinds) == high_rhat
    if r["mcmc"]["divergences"]:
        assert "divergences" in kinds
    html = (analysed / "report.html").read_text()
    assert "warning(s) — read before the numbers" in html
    assert html.index("warnbox") < html.index("<h2>Data</h2>")  # before the numbers
    pv = r["provenance"]
    assert pv["command"].startswith("hai ") and "--chains" in pv["command"]
    assert pv["versions"]["numpy"] == np.__version__ and pv["versions"]["pandas"] == pd.__version__
    assert pv["python"] and pv["platform"] and "Provenance" in html


def test_warnings_name_divergences_rhat_and_missed_ticks() -> None:
    from experiments.analysis.checks import warnings

    mcmc = {"divergences": 929, "draws": 4000, "rhat_max": 1.05, "ess_bulk_min": 2000.0, "chains": 4}
    trials = pd.DataFrame({"missed_ticks": [0, 82, 3]})
    w = {x["kind"]: x["message"] for x in warnings(mcmc, {"n_tasks_interrupted": 0}, trials)}
    assert set(w) == {"divergences", "rhat", "missed_ticks"}
    assert (
        "929 divergent" in w["divergences"] and "1.050" in w["rhat"] and "85 missed" in w["missed_ticks"] and "2 trial" in w["missed_ticks"]
    )
    assert (
        warnings(
            {"divergences": 0, "draws": 4000, "rhat_max": 1.001, "ess_bulk_min": 3000.0, "chains": 4},
            {},
            pd.DataFrame({"missed_ticks": [0]}),
        )
        == []
    )


def test_questionnaire_items_are_tested_like_the_measures(export_copy: Path, tmp_path: Path) -> None:
    e = read_export(export_copy)
    rows = []
    for pid, trial, cond in e.trials[["participant_id", "trial", "condition"]].itertuples(index=False, name=None):
        safety = {"RW": 2}.get(cond, 6)
        rows += [(pid, trial, cond, "safety", str(safety + (trial % 2))), (pid, trial, cond, "comments", "fine")]
    q = pd.DataFrame(rows, columns=list(QUESTIONNAIRE_COLUMNS))
    src = write_export(
        tmp_path / "with_items", samples=e.samples, trials=e.trials, participants=e.participants, questionnaire=q, meta=e.meta.model_dump()
    )
    r = run_analysis(src, tmp_path / "out", chains=1, iter=60, warmup=30, seed=1)
    items = r["questionnaire"]["items"]
    assert set(items) == {"safety"}  # free text is not tested
    s = items["safety"]
    assert list(s["by_condition"]) == CONDS and s["by_condition"]["RW"]["mean"] < s["by_condition"]["psi=0.01"]["mean"]
    assert s["anova"]["p"] < 0.01 and len(s["tukey"]) == 6 and "coefficients" in s["mixed"]
    html = (tmp_path / "out" / "report.html").read_text()
    assert "Items by condition" in html and "<code>safety</code>" in html


def test_the_sweep_and_the_power_analysis_get_hai_analyzes_numbers_from_the_same_data(small_export: Path, analysed: Path) -> None:
    """One pipeline (experiments/analysis/primary.py): a seed of `hai simulate sweep` or `power`
    analysed from the export's tables gives what `hai analyze` wrote for it, with the same MCMC."""
    from experiments.analysis.analyze import without_pilots
    from experiments.simulation import power, sweep

    results = json.loads((analysed / "results.json").read_text())
    exp, _ = without_pilots(read_export(small_export))
    sim = {"samples": exp.samples, "trials": exp.trials}
    rows = {r["condition"]: r for r in sweep.seed_rows(3, sim, sweep.SweepConfig(chains=2, iterations=400, warmup=200))}
    assert sorted(rows) == sorted(results["conditions"]) == sorted(CONDS)
    tukey = {(t["a"], t["b"]): t for t in results["avoid"]["tukey"]}
    for c, row in rows.items():
        assert row["n"] == results["avoid"]["by_condition"][c]["n"]
        for m in ("avoid", "movement"):
            assert row[f"{m}_mean"] == pytest.approx(results[m]["by_condition"][c]["mean"], rel=1e-12)
            assert row[f"{m}_F"] == pytest.approx(results[m]["anova"]["F"], rel=1e-12)
            assert row[f"{m}_p"] == pytest.approx(results[m]["anova"]["p"], rel=1e-12)
        if c != "psi=0.001":
            assert row["avoid_tukey_p_vs_lowest"] == pytest.approx(tukey[("psi=0.001", c)]["p_adj"], rel=1e-12)
        assert row["p_mu1_positive"] == pytest.approx(results["bayes"][c]["p_mu1_positive"], abs=1e-12)
        assert row["mu1_mean"] == pytest.approx(results["bayes"][c]["mu1_mean"], rel=1e-9)
    got = power.analyse(sim, 3, power.PowerConfig(chains=2, iterations=400, warmup=200))
    # h2_by_condition is the power analysis's own second fit, which `hai analyze` does not make.
    assert got["detect"].pop("h2_by_condition") in (True, False)
    assert got["detect"] == power.detect(results["avoid"], results["movement"], results["repeated"]["avoid"], results["bayes"])
    assert got["p_mu1_positive"] == pytest.approx(results["bayes"]["psi=0.001"]["p_mu1_positive"], abs=1e-12)
