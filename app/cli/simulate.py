"""`hai simulate figures|experiment|sweep|sbc|power`: the model run headless, the paper's figures, whole experiments, sweeps over seeds, calibration and power."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from app.cli.common import fail
from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS

simulate = typer.Typer(help="Run the model headless: the paper's figures and whole simulated experiments.", no_args_is_help=True)


@simulate.command("figures")
def figures(out: Path = typer.Option(..., "--out", help="folder for the PNGs and simulation.json")) -> None:
    """Reproduce the paper's Fig. 2 and Figs. 8-9 (docs/MODEL.md) and write simulation.json.

    Each line printed is the caption of its figure panel, taken from simulation.json.
    """
    from experiments.simulation.sim_figures import make_figures

    summary = make_figures(out)
    for kind, rows in summary.items():
        typer.echo(f"{kind}:")
        for vals in rows.values():
            typer.echo("  " + vals["panel_title"].replace("\n", "  "))
    typer.echo(f"wrote {out}/fig2_behaviour.png, fig8_reject.png, fig9_approach.png, simulation.json")


@simulate.command("experiment")
def experiment(
    out: Path = typer.Option(..., "--out", help="export folder to write"),
    conditions: str = typer.Option(",".join(PAPER_CONDITIONS), help="condition strings: psi=<x>, RW, still"),
    trials_per_condition: str = typer.Option(",".join(map(str, PAPER_COUNTS)), help="one count per condition, or one for all"),
    participants: int = typer.Option(None, help="participants sharing the trials (1-3 each; default 23 for the paper's design)"),
    population: str = typer.Option("default", help="default, or null (psi_P = 0: H2's null)"),
    g_rate_hz: float = typer.Option(20.0, help="how often the robot's g applies psi per second"),
    estimator: str = typer.Option("held", help="the robot's h: held (default), window or one-step (the paper's)"),
    seed: int = typer.Option(1, help="master seed: the same seed writes the same files"),
    overwrite: bool = typer.Option(False, help="replace OUT if it is not empty"),
    locomotion: str = typer.Option("keyboard", help="keyboard (the browser lab: no gait sway) or treadmill (stride sway per participant)"),
    learning_rate: float = typer.Option(0.0, help="participants' delta-rule learning rate per task, in [0, 1] (0: no learning)"),
) -> None:
    """Run the paper's design headless: simulated participants doing 1-3 trials each."""
    from experiments.simulation.design import parse_conditions, parse_counts
    from experiments.simulation.simulate import POPULATIONS, estimator_options, simulate_experiment

    if population not in POPULATIONS:
        fail(f"--population must be one of {', '.join(POPULATIONS)}; got {population!r}")
    _check_participants(locomotion, learning_rate)
    try:
        conds = parse_conditions(conditions)
        counts = parse_counts(trials_per_condition, len(conds))
        robot = {"g_rate_hz": g_rate_hz, **estimator_options(estimator)}
        path = simulate_experiment(out, trials_per_condition=counts, conditions=conds, participants=participants, seed=seed,
                                   population=POPULATIONS[population], robot=robot, overwrite=overwrite,
                                   locomotion=locomotion, learning_rate=learning_rate)  # type: ignore[arg-type]  # fmt: skip
    except (FileExistsError, ValueError) as err:
        fail(str(err))
    typer.echo(f"wrote {sum(counts)} simulated trials to {path}")


@simulate.command("sweep")
def sweep(
    seeds: int = typer.Option(..., help="number of seeds (1..N); finished seeds in OUT are kept"),
    out: Path = typer.Option(..., "--out", help="folder for per_seed.csv, summary.json, seeds/"),
    chains: int = typer.Option(4),
    iterations: int = typer.Option(2000, "--iter", help="per chain, warm-up included"),
    warmup: int = typer.Option(1000),
    scheduler: str = typer.Option(None, help="address of a running Dask scheduler"),
    population: str = typer.Option("default", help="default, or null (psi_P = 0)"),
    g_rate_hz: float = typer.Option(20.0),
    estimator: str = typer.Option("held"),
    covariates: bool = typer.Option(False, help="also fit the Bayesian model with first-task and after-object covariates"),
    locomotion: str = typer.Option("keyboard", help="keyboard or treadmill"),
    learning_rate: float = typer.Option(0.0, help="participants' delta-rule learning rate per task"),
) -> None:
    """The paper's design over many seeds: one tidy table and the shares of seeds where each finding holds."""
    from experiments.simulation.sweep import SweepConfig, run_sweep

    _check_participants(locomotion, learning_rate)
    try:
        cfg = SweepConfig(population=population, g_rate_hz=g_rate_hz, estimator=estimator, chains=chains,
                          iterations=iterations, warmup=warmup, covariates=covariates,
                          locomotion=locomotion, learning_rate=learning_rate)  # fmt: skip
        summary = run_sweep(out, seeds, cfg, scheduler=scheduler, log=lambda m: typer.echo(m, err=True))
    except ValueError as err:
        fail(str(err))
    typer.echo(json.dumps(summary["share"]))


@simulate.command("sbc")
def sbc(
    datasets: int = typer.Option(200, help="data sets drawn from the prior, simulated and fitted"),
    out: Path = typer.Option(None, "--out", help="folder for sbc.json, ranks.csv and rank_histograms.png"),
    draws: int = typer.Option(99, help="posterior draws kept per fit after thinning (ranks take draws + 1 values)"),
    thin: int = typer.Option(4, help="keep every thin-th draw (SBC needs nearly independent draws)"),
    warmup: int = typer.Option(400),
    bins: int = typer.Option(10, help="rank histogram bins; draws + 1 must be a multiple"),
    seed: int = typer.Option(1),
    workers: int = typer.Option(1, help="local Dask worker processes"),
    scheduler: str = typer.Option(None, help="address of a running Dask scheduler"),
    repeated: bool = typer.Option(
        False, "--repeated", help="the repeated-measures model (participant level, trial order, spreads per condition)"
    ),
    as_json: bool = typer.Option(False, "--json", help='last line: {"parameters": {name: {"chi2_p", ...}}, ...}'),
) -> None:
    """Simulation-based calibration of the Bayesian model: a rank histogram and a chi-square uniformity test per parameter."""
    import pandas as pd

    from experiments.simulation.sbc import SBCConfig, rank_figure, run_sbc

    try:
        cfg = SBCConfig(datasets=datasets, draws=draws, thin=thin, warmup=warmup, bins=bins, seed=seed, repeated=repeated)
        summary, results = run_sbc(cfg, workers=workers, scheduler=scheduler, progress=not as_json, log=lambda m: typer.echo(m, err=True))
    except ValueError as err:
        fail(str(err))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "sbc.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        pd.DataFrame([{"index": r["index"], "divergences": r["divergences"], **r["ranks"]} for r in results]).to_csv(
            out / "ranks.csv", index=False
        )
        (out / "rank_histograms.png").write_bytes(rank_figure(summary))
    if not as_json:
        for name, p in summary["parameters"].items():
            typer.echo(f"{name:<20} chi2 {p['chi2']:7.2f}  p {p['chi2_p']:.3f}  {'uniform' if p['chi2_p'] > 0.01 else 'NOT uniform'}")
    typer.echo(json.dumps(summary) if as_json else f"{summary['datasets']} data sets, {summary['divergent_datasets']} with divergences")


@simulate.command("power")
def power(
    participants: str = typer.Option("10,20,30,40", help="designs: numbers of participants, comma-separated (23 is the paper's)"),
    seeds: int = typer.Option(..., help="seeds per design"),
    out: Path = typer.Option(..., "--out", help="folder for runs/, power.json and power.png; finished runs are kept"),
    population: str = typer.Option("default"),
    learning_rate: str = typer.Option(
        "0",
        help="the participants' delta-rule learning rates per task, in [0, 1], comma-separated: every design runs at each (0: no learning, H2's null)",
    ),
    locomotion: str = typer.Option("keyboard", help="keyboard or treadmill"),
    chains: int = typer.Option(2, help="the Bayesian model's sampler for H2 (cheaper than the paper's 4 x 10,000)"),
    iterations: int = typer.Option(800, "--iter"),
    warmup: int = typer.Option(300),
    workers: int = typer.Option(1, help="local Dask worker processes"),
    scheduler: str = typer.Option(None, help="address of a running Dask scheduler"),
    as_json: bool = typer.Option(
        False, "--json", help='last line: {"designs": [{"participants", "h1_anova": {"power", "low", "high"}, ...}], ...}'
    ),
) -> None:
    """Power per design and hypothesis over simulated experiments, the smallest detectable effects, and the paper's design under a normal model."""
    from experiments.analysis.bayes import check_mcmc_settings
    from experiments.simulation.power import HYPOTHESES, PowerConfig, paper_normal, power_figure, run_power

    try:
        ps = tuple(int(x) for x in participants.split(",") if x.strip())
    except ValueError:
        fail(f"--participants must be integers separated by commas, got {participants!r}")
    try:
        rates = tuple(float(x) for x in learning_rate.split(",") if x.strip())
    except ValueError:
        fail(f"--learning-rate must be numbers in [0, 1] separated by commas, got {learning_rate!r}")
    try:
        check_mcmc_settings(chains, iterations, warmup)
        cfg = PowerConfig(participants=ps, population=population, chains=chains, iterations=iterations, warmup=warmup,
                          learning_rates=rates, locomotion=locomotion)  # fmt: skip
        summary = run_power(
            out, seeds, cfg, workers=workers, scheduler=scheduler, progress=not as_json, log=lambda m: typer.echo(m, err=True)
        )
    except ValueError as err:
        fail(str(err))
    summary["paper_normal"] = paper_normal()
    (out / "power.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    (out / "power.png").write_bytes(power_figure(summary))
    if not as_json:
        typer.echo(f"{'participants':>12}  {'learning':>8}  " + "  ".join(f"{h:>18}" for h in HYPOTHESES))
        for d in summary["designs"]:
            typer.echo(
                f"{d['participants']:>12}  {d['learning_rate']:>8g}  "
                + "  ".join(
                    f"{d[h]['power']:5.2f} [{d[h]['low']:.2f}, {d[h]['high']:.2f}]" if d[h]["seeds"] else f"{'no run has it':>18}"
                    for h in HYPOTHESES
                )
            )
        pn = summary["paper_normal"]
        typer.echo(
            f"paper's design, normal model: ANOVA {pn['h1']['anova']:.3f}, Tukey psi=0.001 above all {pn['h1']['tukey_first_above_all']:.3f}; "
            f"80 % needs {pn['h1_tukey_80']['trials_per_condition']} trials per condition"
        )
    typer.echo(json.dumps(summary) if as_json else f"wrote {out / 'power.json'} and {out / 'power.png'}")


@simulate.command("sweep-power")
def sweep_power_cmd(
    sweeps: list[Path] = typer.Argument(..., help="sweep folders (hai simulate sweep --out): each one's per_seed.csv"),
    out: Path = typer.Option(None, "--out", help="also write the result (JSON)"),
    as_json: bool = typer.Option(
        False, "--json", help='last line: {SWEEP: {"participants", "seeds", "h1_anova": {"power", "low", "high", "detected"}, ...}}'
    ),
) -> None:
    """Power at the paper's design (23 participants) from sweeps already run: the share of their seeds
    detecting each hypothesis by `hai simulate power`'s rules, with Wilson 95 % intervals."""
    import pandas as pd

    from experiments.simulation.power import sweep_power

    result = {}
    for folder in sweeps:
        f = folder / "per_seed.csv"
        if not f.is_file():
            fail(f"{folder} has no per_seed.csv (not a `hai simulate sweep` folder)")
        try:
            result[str(folder)] = sweep_power(pd.read_csv(f))
        except (KeyError, ValueError) as err:
            fail(f"{f}: {err}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    if not as_json:
        for name, r in result.items():
            typer.echo(
                f"{name} ({r['seeds']} seeds): "
                + ", ".join(
                    f"{h} {r[h]['power']:.2f} [{r[h]['low']:.2f}, {r[h]['high']:.2f}]" for h in ("h1_anova", "h1_tukey", "h2", "h3")
                )
            )
    typer.echo(json.dumps(result) if as_json else "")


def _check_participants(locomotion: str, learning_rate: float) -> None:
    if locomotion not in ("keyboard", "treadmill"):
        fail(f"--locomotion must be keyboard or treadmill; got {locomotion!r}")
    if not 0.0 <= learning_rate <= 1.0:
        fail(f"--learning-rate must lie in [0, 1]; got {learning_rate}")


def register(app: typer.Typer) -> None:
    app.add_typer(simulate, name="simulate")
