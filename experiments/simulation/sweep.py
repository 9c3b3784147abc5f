"""`hai simulate sweep`: the simulated experiment over many seeds, on Dask (docs/reproduction/).

Each seed simulates the whole design and analyses it as `hai analyze` does (ANOVA, Tukey,
the hierarchical Bayesian model with reduced MCMC). A finished seed is written to
DIR/seeds/seed-NNNN.json at once, so an interrupted sweep resumes where it stopped; at the
end DIR/per_seed.csv (one row per seed x condition) and DIR/summary.json are written
from every seed file, and DIR/sweep.json records the settings and timing.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.analysis.extras import require_analysis
from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS
from model.tasks import OBJECT, kind_of

SEEDS_DIR = "seeds"
PER_SEED_COLUMNS = (
    "seed", "condition", "n", "avoid_mean", "avoid_sd", "movement_mean", "movement_sd",
    "avoid_F", "avoid_p", "avoid_cohens_f", "movement_F", "movement_p", "movement_cohens_f",
    "avoid_tukey_diff_vs_lowest", "avoid_tukey_p_vs_lowest", "movement_tukey_diff_vs_rw", "movement_tukey_p_vs_rw",
    "p_mu1_positive", "mu1_mean", "rhat_max", "n_groups", "p_mu1_positive_cov", "mu1_mean_cov",
)  # fmt: skip
COVARIATES = ("first_task", "after_object")


@dataclass(frozen=True)
class SweepConfig:
    """What every seed runs: the design, the population and the robots' settings, the MCMC."""

    conditions: tuple[str, ...] = PAPER_CONDITIONS
    counts: tuple[int, ...] = PAPER_COUNTS
    participants: int | None = None
    population: str = "default"  # a key of experiments.simulation.simulate.POPULATIONS
    g_rate_hz: float = 20.0
    estimator: str = "held"
    chains: int = 4
    iterations: int = 2_000
    warmup: int = 1_000
    covariates: bool = False  # also fit the Bayesian model with COVARIATES
    locomotion: str = "keyboard"  # keyboard or treadmill (model/simulation.py draw_participant)
    learning_rate: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def key(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


def add_covariates(pole: pd.DataFrame, tasks: pd.DataFrame) -> pd.DataFrame:
    """first_task: the task is task 1 of its trial (it starts from the start pose);
    after_object: the previous task of the trial was an object task (it starts next to the robot)."""
    t = tasks.sort_values(["participant_id", "trial", "task"])
    prev = t.groupby(["participant_id", "trial"])["target"].shift(1)
    after = prev.map(lambda t: kind_of(t) is OBJECT).astype(float).to_numpy()
    lookup = pd.DataFrame({"participant_id": t["participant_id"], "trial": t["trial"], "task": t["task"], "after_object": after})
    out = pole.merge(lookup, on=["participant_id", "trial", "task"], how="left")
    out["first_task"] = (out["task"].astype(int) == 1).astype(float)
    out["after_object"] = out["after_object"].fillna(0.0)
    return out


def run_seed(seed: int, cfg: SweepConfig) -> dict[str, Any]:
    """Simulate and analyse one seed; the rows of per_seed.csv for it."""
    from experiments.simulation.simulate import POPULATIONS, estimator_options, simulate_frames

    t0, cpu0 = time.perf_counter(), time.process_time()
    robot = {"g_rate_hz": cfg.g_rate_hz, **estimator_options(cfg.estimator), **cfg.extra}
    sim = simulate_frames(
        trials_per_condition=cfg.counts, conditions=cfg.conditions, participants=cfg.participants, seed=seed,
        population=POPULATIONS[cfg.population], robot=robot, workers=1,
        locomotion=cfg.locomotion, learning_rate=cfg.learning_rate,  # type: ignore[arg-type]
    )  # fmt: skip
    t_sim = time.perf_counter()
    rows = seed_rows(seed, sim, cfg)
    # CPU seconds beside wall seconds: on a shared machine the wall time says more about the
    # neighbours than about the sweep, while the CPU time is what a quiet core would need.
    return {
        "seed": seed,
        "rows": rows,
        "seconds": time.perf_counter() - t0,
        "sim_seconds": t_sim - t0,
        "cpu_seconds": time.process_time() - cpu0,
    }


def seed_rows(seed: int, sim: Mapping[str, pd.DataFrame], cfg: SweepConfig) -> list[dict[str, Any]]:
    """per_seed.csv's rows of one simulated experiment (its samples and trials), analysed as `hai analyze` does."""
    from experiments.analysis import bayes
    from experiments.analysis.primary import paper_fit, primary
    from experiments.data.schema import RW
    from experiments.data.tasks import build_tasks

    p = primary(sim["trials"], build_tasks(sim["samples"]))
    tasks, trials, order, avoid, movement, pole = p.tasks, p.trials, p.order, p.avoid, p.movement, p.pole
    fit = paper_fit(p, chains=cfg.chains, iterations=cfg.iterations, warmup=cfg.warmup, seed=seed, cores=1)
    cov = None
    if cfg.covariates:
        pc = add_covariates(pole, tasks)
        cov = bayes.fit(pc[["trial_id", "condition", "m", "a_void", *COVARIATES]], order, chains=cfg.chains,
                        iterations=cfg.iterations, warmup=cfg.warmup, seed=seed, covariates=COVARIATES, cores=1)  # fmt: skip
    lowest = next((c for c in order if c.startswith("psi=")), None)
    a_pairs = {(t["a"], t["b"]): t for t in avoid["tukey"]}
    m_pairs = {(t["a"], t["b"]): t for t in movement["tukey"]}
    rows = []
    for c in order:
        ta = a_pairs.get((lowest, c)) if c != lowest else None
        tm = m_pairs.get((c, RW)) if c != RW else None
        ba, bm = avoid["by_condition"].get(c, {}), movement["by_condition"].get(c, {})
        b = fit.summary.get(c, {})
        bc = cov.summary.get(c, {}) if cov is not None else {}
        rows.append({
            "seed": seed, "condition": c, "n": ba.get("n"),
            "avoid_mean": ba.get("mean"), "avoid_sd": ba.get("sd"), "movement_mean": bm.get("mean"), "movement_sd": bm.get("sd"),
            "avoid_F": avoid["anova"]["F"], "avoid_p": avoid["anova"]["p"], "avoid_cohens_f": avoid["anova"]["cohens_f"],
            "movement_F": movement["anova"]["F"], "movement_p": movement["anova"]["p"], "movement_cohens_f": movement["anova"]["cohens_f"],
            # diff = mean(c) - mean(lowest psi): negative when the lowest psi has the higher a_void.
            "avoid_tukey_diff_vs_lowest": ta["diff"] if ta else None, "avoid_tukey_p_vs_lowest": ta["p_adj"] if ta else None,
            # diff = mean(RW) - mean(c): positive when RW makes the approach longer.
            "movement_tukey_diff_vs_rw": tm["diff"] if tm else None, "movement_tukey_p_vs_rw": tm["p_adj"] if tm else None,
            "p_mu1_positive": b.get("p_mu1_positive"), "mu1_mean": b.get("mu1_mean"), "rhat_max": b.get("rhat_max"),
            "n_groups": int(trials["participant_id"].nunique()),
            "p_mu1_positive_cov": bc.get("p_mu1_positive"), "mu1_mean_cov": bc.get("mu1_mean"),
        })  # fmt: skip
    return rows


def summarise(per_seed: pd.DataFrame, conditions: Sequence[str]) -> dict[str, Any]:
    """summary.json: the shares of seeds in which the paper's findings hold, and P(mu1 > 0) per seed."""
    seeds = sorted(per_seed["seed"].unique())
    lowest = next((c for c in conditions if c.startswith("psi=")), None)
    h1_high = h1_tukey = h3 = 0
    for s in seeds:
        d = per_seed[per_seed["seed"] == s].set_index("condition")
        if lowest in d.index and d["avoid_mean"].notna().any():
            h1_high += d["avoid_mean"].idxmax() == lowest
            others = d.drop(index=lowest)
            h1_tukey += bool(
                len(others) and ((others["avoid_tukey_diff_vs_lowest"] < 0) & (others["avoid_tukey_p_vs_lowest"] < 0.05)).all()
            )
        if "RW" in d.index and d["movement_mean"].notna().any():
            h3 += d["movement_mean"].idxmax() == "RW"
    n = len(seeds)
    share = {"h1_highest": h1_high / n, "h1_tukey_all": h1_tukey / n, "h3_rw_largest_movement": h3 / n} if n else {}
    p = {
        c: [_num(v) for v in per_seed[per_seed["condition"] == c].sort_values("seed")["p_mu1_positive"]]
        for c in conditions
        if (per_seed["condition"] == c).any()
    }
    return {"seeds": n, "share": share, "p_mu1_positive": p}


def _num(v: Any) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _seed_file(out: Path, seed: int) -> Path:
    return out / SEEDS_DIR / f"seed-{seed:04d}.json"


def _clean(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return _num(float(o))
    return o


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_clean(obj), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)  # a crash leaves the old file or none, never half of one


def run_sweep(
    out_dir: str | Path,
    seeds: int,
    cfg: SweepConfig = SweepConfig(),
    *,
    first_seed: int = 1,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run seeds first_seed .. first_seed + seeds - 1 (skipping finished ones) and write the tables."""
    from experiments.analysis.bayes import check_mcmc_settings

    if seeds < 1:
        raise ValueError("--seeds must be at least 1")
    check_mcmc_settings(cfg.chains, cfg.iterations, cfg.warmup)
    out = Path(out_dir)
    (out / SEEDS_DIR).mkdir(parents=True, exist_ok=True)
    settings_file = out / "sweep.json"
    if settings_file.exists():
        before = json.loads(settings_file.read_text(encoding="utf-8")).get("config")
        if before is not None and before != json.loads(cfg.key()):
            raise ValueError(f"{out} holds a sweep with other settings ({settings_file}); use another --out")
    say = log or (lambda _m: None)
    wanted = list(range(first_seed, first_seed + seeds))
    todo = [s for s in wanted if not _seed_file(out, s).exists()]
    say(f"{len(wanted) - len(todo)} of {len(wanted)} seeds already done in {out}; running {len(todo)}")
    t0 = time.perf_counter()
    load_before = os.getloadavg()
    if todo:
        require_analysis("hai simulate sweep", ("dask", "distributed", "pymc", "arviz"))
        from experiments.simulation.cluster import run_all

        jobs = [(s, cfg) for s in todo]
        for res in run_all(run_seed, jobs, workers=workers or os.cpu_count() or 1, scheduler=scheduler, progress=progress, desc="seeds"):
            _write_json(_seed_file(out, res["seed"]), res)
    wall = time.perf_counter() - t0
    results = [json.loads(_seed_file(out, s).read_text(encoding="utf-8")) for s in wanted]
    per_seed = pd.DataFrame([r for res in results for r in res["rows"]], columns=list(PER_SEED_COLUMNS))
    per_seed.to_csv(out / "per_seed.csv", index=False, na_rep="", lineterminator="\n")
    summary = summarise(per_seed, cfg.conditions)
    _write_json(out / "summary.json", summary)
    _write_json(settings_file, {
        "config": json.loads(cfg.key()), "seeds": wanted, "ran_now": todo, "wall_seconds_now": wall,
        "seed_seconds": {str(r["seed"]): r["seconds"] for r in results},
        "seed_sim_seconds": {str(r["seed"]): r.get("sim_seconds") for r in results},
        "seed_cpu_seconds": {str(r["seed"]): r.get("cpu_seconds") for r in results},
        "loadavg_before": list(load_before), "loadavg_after": list(os.getloadavg()), "cpu_count": os.cpu_count(),
        "scheduler": scheduler or "local",
    })  # fmt: skip
    return summary
