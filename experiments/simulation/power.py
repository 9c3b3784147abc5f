"""Power analysis for planning a study (`hai simulate power`, docs/reproduction/POWER.md).

For each design (P participants; trials per condition in the paper's proportions, 54
trials for 23 people) and seed, the experiment is simulated and analysed, and each
hypothesis is "detected" or not:

- ``h1_anova``: ANOVA of the per-trial a_void, p < 0.05, with psi=0.001 the highest mean;
- ``h1_tukey``: Tukey HSD puts psi=0.001 above each other condition, p_adj < 0.05;
- ``h1_mixed``: the same pairs by the per-trial mixed model with a participant intercept
  (experiments/analysis/repeated.py, Holm), the repeated-measures counterpart;
- ``h2``: the paper's Bayesian model gives P(mu1 > 0) >= 0.95 for psi=0.001;
- ``h2_by_condition``: the same with each condition's own spreads (sigma0, sigma1, sigma2;
  experiments/analysis/bayes.py): the paper's model lends psi=0.001 the smaller spreads of
  the other conditions;
- ``h3``: Tukey HSD puts RW's movement above each model robot's, p_adj < 0.05.

Power is the share of seeds that detect, with Wilson's 95 % interval. The smallest
detectable effect at 80 % power is computed from the design and the simulated spread
(normal theory: Tukey's critical range, the noncentral F, the posterior SD of mu1).

``normal_power`` is the cheap check from published means and SDs: groups drawn as normal
with the paper's n, means and SDs, trials independent (which the paper assumed).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.stats

from experiments.data.schema import RW
from experiments.simulation.design import PAPER_CONDITIONS, PAPER_COUNTS, PAPER_PARTICIPANTS

HYPOTHESES = ("h1_anova", "h1_tukey", "h1_mixed", "h2", "h2_by_condition", "h3")
#: What a sweep's per_seed.csv cannot tell (it keeps neither the mixed model's pairs nor a second Bayesian fit).
NOT_IN_SWEEPS = ("h1_mixed", "h2_by_condition")
ALPHA = 0.05
POWER = 0.80


@dataclass(frozen=True)
class PowerConfig:
    participants: tuple[int, ...] = (10, 20, 30, 40)
    population: str = "default"
    # A cheaper sampler than the paper's 4 x 10,000: H2 is read off P(mu1 > 0) >= 0.95, whose
    # Monte Carlo error at 2 x 500 kept draws is about 0.007 (binomial), small beside its
    # spread over seeds.
    chains: int = 2
    iterations: int = 800
    warmup: int = 300
    #: The simulated participants' delta-rule learning rates (docs/MODEL.md): every design is
    #: run at each; 0 is no learning, H2's null.
    learning_rates: tuple[float, ...] = (0.0,)
    locomotion: str = "keyboard"

    def key(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    def check(self) -> None:
        """ValueError with the option's name for a setting the simulation cannot run."""
        from experiments.simulation.simulate import POPULATIONS

        if not self.participants or min(self.participants) < 2:
            raise ValueError("--participants: numbers of at least 2, comma-separated")
        if self.population not in POPULATIONS:
            raise ValueError(f"--population must be one of {', '.join(POPULATIONS)}; got {self.population!r}")
        if not self.learning_rates or any(not 0.0 <= r <= 1.0 for r in self.learning_rates):
            raise ValueError(f"--learning-rate: rates in [0, 1], comma-separated; got {','.join(map(str, self.learning_rates)) or 'none'}")
        if len(set(self.learning_rates)) != len(self.learning_rates):
            raise ValueError(f"--learning-rate lists a rate twice: {','.join(map(str, self.learning_rates))}")
        if self.locomotion not in ("keyboard", "treadmill"):
            raise ValueError(f"--locomotion must be keyboard or treadmill; got {self.locomotion!r}")


def counts_for(participants: int) -> tuple[int, ...]:
    """Trials per condition for a design of ``participants`` people, in the paper's proportions."""
    if participants < 2:
        raise ValueError(f"a design needs at least 2 participants, got {participants}")
    return tuple(max(2, round(participants * c / PAPER_PARTICIPANTS)) for c in PAPER_COUNTS)


def wilson(k: int, n: int, z: float = float(scipy.stats.norm.ppf(0.975))) -> tuple[float, float]:
    """Wilson's score interval for a share k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # The interval holds k / n; in floats its end can miss it by an ulp (80 of 80 gave a high of
    # 0.9999999999999999, and the power figure's error bar below its point failed to draw).
    return (min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half)))


def _above_all(pairs: Sequence[Mapping[str, Any]], top: str, others: Sequence[str], p_key: str, sign: float) -> bool:
    """``top`` is above each of ``others`` in the pairwise table (diff = mean(b) - mean(a)), p < ALPHA."""
    got = 0
    for t in pairs:
        if t[p_key] is None:
            continue
        if t["a"] == top and t["b"] in others and sign * t["diff"] < 0 and t[p_key] < ALPHA:
            got += 1
        elif t["b"] == top and t["a"] in others and sign * t["diff"] > 0 and t[p_key] < ALPHA:
            got += 1
    return got == len(others)


def detect(
    avoid: Mapping[str, Any],
    movement: Mapping[str, Any],
    mixed: Mapping[str, Any],
    bayes: Mapping[str, Any],
    bayes_by_condition: Mapping[str, Any] | None = None,
) -> dict[str, bool]:
    """Which hypotheses one analysed experiment detects (the rules of this module's docstring);
    ``h2_by_condition`` only when its fit is given."""
    conds = list(avoid["by_condition"])
    low, rw = PAPER_CONDITIONS[0], RW
    means = {c: avoid["by_condition"][c]["mean"] for c in conds}
    others = [c for c in conds if c != low]
    robots = [c for c in movement["by_condition"] if c != rw]
    p = avoid["anova"]["p"]

    def h2(fit: Mapping[str, Any]) -> bool:
        return bool(fit.get(low, {}).get("p_mu1_positive", 0.0) >= 0.95)

    out = {
        "h1_anova": bool(p is not None and p < ALPHA and max(means, key=means.get) == low),
        "h1_tukey": _above_all(avoid["tukey"], low, others, "p_adj", 1.0),
        "h1_mixed": _above_all(mixed.get("pairs", []), low, others, "p_adj", 1.0),
        "h2": h2(bayes),
        "h3": _above_all(movement["tukey"], rw, robots, "p_adj", 1.0),
    }
    if bayes_by_condition is not None:
        out["h2_by_condition"] = h2(bayes_by_condition)
    return out


def simulate_design(participants: int, seed: int, cfg: PowerConfig, learning_rate: float) -> dict[str, Any]:
    """One simulated experiment of the design (experiments/simulation/simulate.py's tables in memory)."""
    from experiments.simulation.simulate import POPULATIONS, simulate_frames

    return simulate_frames(trials_per_condition=counts_for(participants), conditions=PAPER_CONDITIONS, participants=participants,
                           seed=seed, population=POPULATIONS[cfg.population], workers=1, locomotion=cfg.locomotion,  # type: ignore[arg-type]
                           learning_rate=learning_rate)  # fmt: skip


def run_one(participants: int, seed: int, cfg: PowerConfig, learning_rate: float = 0.0) -> dict[str, Any]:
    """Simulate and analyse one design, learning rate and seed; its detections and the spreads the smallest detectable effects need."""
    t0 = time.perf_counter()
    sim = simulate_design(participants, seed, cfg, learning_rate)
    return {
        "participants": participants,
        "seed": seed,
        "learning_rate": sim["meta"]["config"]["learning_rate"],
        **analyse(sim, seed, cfg),
        "seconds": time.perf_counter() - t0,
    }


def analyse(sim: Mapping[str, Any], seed: int, cfg: PowerConfig) -> dict[str, Any]:
    """One simulated experiment (its samples and trials) analysed as `hai analyze` does: the detections and the spreads."""
    from experiments.analysis import repeated
    from experiments.analysis.primary import paper_fit, primary
    from experiments.data.tasks import build_tasks

    p = primary(sim["trials"], build_tasks(sim["samples"]))
    mixed = repeated.per_trial_mixed(p.trials, p.order, "a_void")
    fit = paper_fit(p, chains=cfg.chains, iterations=cfg.iterations, warmup=cfg.warmup, seed=seed, cores=1)
    by_cond = paper_fit(p, chains=cfg.chains, iterations=cfg.iterations, warmup=cfg.warmup, seed=seed, cores=1, spreads_by_condition=True)
    return {
        "detect": detect(p.avoid, p.movement, mixed, fit.summary, by_cond.summary),
        "avoid_sd_within": _pooled_sd(p.avoid["by_condition"]),
        "movement_sd_within": _pooled_sd(p.movement["by_condition"]),
        **_mu1_of_lowest(fit.summary),
        "by_condition": {**_mu1_of_lowest(by_cond.summary), "sigma2": {c: s["sigma2_mean"] for c, s in by_cond.summary.items()}},
    }


def _mu1_of_lowest(summary: Mapping[str, Mapping[str, float]]) -> dict[str, float | None]:
    """psi=0.001's mu1 in one fit's summary: its posterior SD (from the 95 % interval), P(mu1 > 0) and mean."""
    low = summary.get(PAPER_CONDITIONS[0], {})
    return {
        "mu1_sd": (low["mu1_q975"] - low["mu1_q025"]) / 3.92 if low else None,
        "p_mu1_positive": low.get("p_mu1_positive"),
        "mu1_mean": low.get("mu1_mean"),
    }


def _pooled_sd(by: Mapping[str, Mapping[str, Any]]) -> float:
    ss = sum((b["n"] - 1) * b["sd"] ** 2 for b in by.values() if b["sd"] is not None)
    df = sum(b["n"] - 1 for b in by.values() if b["sd"] is not None)
    return math.sqrt(ss / df) if df > 0 else math.nan


def smallest_effects(participants: int, sd_avoid: float, sd_movement: float, mu1_sd: float) -> dict[str, float]:
    """Smallest effects detected with 80 % power by this design (normal theory, trials independent).

    Tukey: a pair differing by d is found when d / SE exceeds q_crit / sqrt(2); 80 % power
    needs d = (q_crit / sqrt(2) + z_0.8) SE for the design's smallest pair of groups. ANOVA:
    the Cohen's f whose noncentral F (lambda = f^2 N) exceeds F_crit with 80 % probability.
    H2: P(mu1 > 0) >= 0.95 needs mu1 / sd >= z_0.95, so mu1 = (z_0.95 + z_0.8) sd.
    """
    counts = np.array(counts_for(participants))
    k, n = len(counts), int(counts.sum())
    q = scipy.stats.studentized_range.ppf(1 - ALPHA, k, n - k)
    z = scipy.stats.norm.ppf(POWER)
    se_unit = math.sqrt(1 / counts[0] + 1 / np.sort(counts[1:])[0])
    f_crit = scipy.stats.f.ppf(1 - ALPHA, k - 1, n - k)

    def power_f(f: float) -> float:
        return float(scipy.stats.ncf.sf(f_crit, k - 1, n - k, f * f * n))

    f_min = scipy.optimize.brentq(lambda f: power_f(f) - POWER, 1e-3, 10.0)
    return {
        "avoid_tukey_diff": (q / math.sqrt(2) + z) * sd_avoid * se_unit,
        "movement_tukey_diff": (q / math.sqrt(2) + z) * sd_movement * se_unit,
        "cohens_f": f_min,
        "mu1": (scipy.stats.norm.ppf(0.95) + z) * mu1_sd,
    }


def summarise(runs: Sequence[Mapping[str, Any]], cfg: PowerConfig) -> dict[str, Any]:
    """One entry of ``designs`` per learning rate and number of participants."""
    designs = []
    for rate, p in [(rate, p) for rate in cfg.learning_rates for p in cfg.participants]:
        rs = [r for r in runs if r["participants"] == p and r.get("learning_rate", 0.0) == rate]
        d: dict[str, Any] = {"participants": p, "learning_rate": rate, "trials_per_condition": list(counts_for(p)), "seeds": len(rs)}
        for h in HYPOTHESES:
            hits = [bool(r["detect"][h]) for r in rs if h in r["detect"]]  # runs stored before a hypothesis was added lack it
            lo, hi = wilson(sum(hits), len(hits))
            d[h] = {"power": sum(hits) / len(hits) if hits else None, "low": lo, "high": hi, "detected": sum(hits), "seeds": len(hits)}
        med = {key: float(np.nanmedian([r[key] for r in rs])) for key in ("avoid_sd_within", "movement_sd_within", "mu1_sd")} if rs else {}
        d["smallest_effect"] = smallest_effects(p, med["avoid_sd_within"], med["movement_sd_within"], med["mu1_sd"]) if rs else {}
        d["median_spread"] = med
        designs.append(d)
    return {"designs": designs, "config": json.loads(cfg.key()), "hypotheses": list(HYPOTHESES)}


def run_power(out_dir: str | Path, seeds: int, cfg: PowerConfig = PowerConfig(), *, workers: int = 1, scheduler: str | None = None,
              progress: bool = False, log: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Every (design, learning rate, seed) on Dask, each written to OUT/runs/ when done (an
    interrupted run resumes); OUT/power.json at the end."""
    from experiments.simulation.cluster import run_all

    if seeds < 1:
        raise ValueError("--seeds must be at least 1")
    cfg.check()
    out = Path(out_dir)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    settings = out / "settings.json"
    if settings.exists() and json.loads(settings.read_text(encoding="utf-8")) != json.loads(cfg.key()):
        raise ValueError(f"{out} holds a power run with other settings ({settings}); use another --out")
    settings.write_text(cfg.key() + "\n", encoding="utf-8")

    def path(p: int, rate: float, s: int) -> Path:
        return out / "runs" / f"p{p:03d}-lr{rate:.3f}-seed{s:04d}.json"

    # Seed-major: an interrupted run has every design and rate at the same number of seeds.
    wanted = [(p, s, rate) for s in range(1, seeds + 1) for rate in cfg.learning_rates for p in cfg.participants]
    todo = [(p, s, cfg, rate) for p, s, rate in wanted if not path(p, rate, s).exists()]
    say = log or (lambda _m: None)
    say(f"{len(wanted) - len(todo)} of {len(wanted)} runs already done in {out}; running {len(todo)}")
    t0, load0 = time.perf_counter(), os.getloadavg()
    for res in run_all(run_one, todo, workers=workers, scheduler=scheduler, progress=progress, desc="designs x rates x seeds"):
        done = path(res["participants"], res["learning_rate"], res["seed"])
        tmp = done.with_suffix(".tmp")
        tmp.write_text(json.dumps(res) + "\n", encoding="utf-8")
        os.replace(tmp, done)
    runs = [json.loads(path(p, rate, s).read_text(encoding="utf-8")) for p, s, rate in wanted]
    summary = summarise(runs, cfg) | {
        "wall_seconds_now": time.perf_counter() - t0,
        "loadavg_before": list(load0),
        "loadavg_after": list(os.getloadavg()),
        "seconds_per_run_median": float(np.median([r["seconds"] for r in runs])),
    }
    (out / "power.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def normal_power(
    means: Sequence[float], sds: Sequence[float], counts: Sequence[int], reps: int = 20_000, seed: int = 1
) -> dict[str, float]:
    """Power of the paper's ANOVA and of its Tukey result (the first group above each other one) for normal groups.

    Each repetition draws every group as Normal(mean, sd) with its n, independently (as the
    paper's analysis assumes); a test is significant when its statistic exceeds the 95 %
    critical value (F, or Tukey's studentized range with the pooled variance), which is
    p < 0.05 without computing p.
    """
    rng = np.random.default_rng(seed)
    n = np.asarray(counts, dtype=float)
    k, N = len(n), n.sum()
    draws = [rng.normal(m, s, (reps, int(c))) for m, s, c in zip(means, sds, counts)]
    mean = np.stack([d.mean(axis=1) for d in draws], axis=1)
    ss_w = sum(((d - d.mean(axis=1, keepdims=True)) ** 2).sum(axis=1) for d in draws)
    grand = (mean * n).sum(axis=1) / N
    ss_b = (n * (mean - grand[:, None]) ** 2).sum(axis=1)
    mse = ss_w / (N - k)
    F = (ss_b / (k - 1)) / mse
    anova = F > scipy.stats.f.ppf(1 - ALPHA, k - 1, N - k)
    q_crit = scipy.stats.studentized_range.ppf(1 - ALPHA, k, N - k)
    above = np.ones(reps, dtype=bool)
    for j in range(1, k):
        q = (mean[:, 0] - mean[:, j]) / np.sqrt(mse / 2 * (1 / n[0] + 1 / n[j]))
        above &= q > q_crit
    first = mean.argmax(axis=1) == 0
    return {
        "anova": float(anova.mean()),
        "anova_first_highest": float((anova & first).mean()),
        "tukey_first_above_all": float(above.mean()),
        "reps": reps,
    }


def paper_normal(reps: int = 20_000) -> dict[str, Any]:
    """The paper's own design under the normal model, and the equal trials per condition its H1 Tukey result needs for 80 %."""
    from experiments.analysis.report import PAPER

    conds = list(PAPER_CONDITIONS)
    av = [PAPER["avoid"]["by_condition"][c] for c in conds]
    mv = [PAPER["movement"]["by_condition"][c] for c in ["RW"] + conds[:-1]]
    out: dict[str, Any] = {
        "h1": normal_power([a["mean"] for a in av], [a["sd"] for a in av], [a["n"] for a in av], reps),
        "h3": normal_power([m["mean"] for m in mv], [m["sd"] for m in mv], [m["n"] for m in mv], reps),
    }
    for n in range(4, 200):
        p = normal_power([a["mean"] for a in av], [a["sd"] for a in av], [n] * len(av), reps // 2, seed=n)
        if p["tukey_first_above_all"] >= POWER:
            out["h1_tukey_80"] = {"trials_per_condition": n, "power": p["tukey_first_above_all"]}
            break
    return out


def power_figure(summary: Mapping[str, Any]) -> bytes:
    """Power against participants per hypothesis, with Wilson 95 % intervals, as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.analysis.figures import to_png

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    rates = sorted({d.get("learning_rate", 0.0) for d in summary["designs"]})
    # Every hypothesis at the first rate; H2, the one learning moves, again at each other rate.
    lines = [(h, rates[0]) for h in summary["hypotheses"]] + [("h2", r) for r in rates[1:]]
    # A hypothesis no stored run has (runs from before it was added) has no line.
    lines = [(h, r) for h, r in lines if all(d[h]["power"] is not None for d in summary["designs"] if d.get("learning_rate", 0.0) == r)]
    for i, (h, rate) in enumerate(lines):
        ds = [d for d in summary["designs"] if d.get("learning_rate", 0.0) == rate]
        x = np.array([d["participants"] for d in ds], dtype=float)
        y = np.array([d[h]["power"] for d in ds], dtype=float)
        err = np.array([[d[h]["power"] - d[h]["low"] for d in ds], [d[h]["high"] - d[h]["power"] for d in ds]])
        label = h if len(rates) == 1 else f"{h}, learning rate {rate:g}"
        ax.errorbar(x + (i - len(lines) / 2) * 0.3, y, yerr=err, marker="o", capsize=3, label=label, ls="-" if rate == rates[0] else "--")
    ds = summary["designs"]
    ax.axhline(POWER, color="0.5", ls="--", lw=1)
    ax.set_xlabel("participants")
    ax.set_ylabel("power (share of seeds detecting)")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(f"{ds[0]['seeds'] if ds else 0} seeds per design; bars: Wilson 95 %", fontsize=9)
    ax.legend(fontsize=8)
    return to_png(fig)


def sweep_detections(per_seed: Any) -> dict[str, list[bool]]:
    """Per seed of a sweep's per_seed.csv (experiments/simulation/sweep.py: the paper's design, 23
    participants), the hypotheses `detect` would find: the same rules on the columns a sweep
    keeps (it has no repeated-measures pairs and no by-condition fit: ``NOT_IN_SWEEPS``)."""
    low, rw = PAPER_CONDITIONS[0], "RW"
    out: dict[str, list[bool]] = {h: [] for h in HYPOTHESES if h not in NOT_IN_SWEEPS}
    for _, d in per_seed.groupby("seed"):
        by = d.set_index("condition")
        if low not in by.index or rw not in by.index:
            raise ValueError(f"a sweep's seed lacks {low} or {rw}: its rows are {', '.join(by.index)}")
        others, robots = by.drop(index=low), by.drop(index=rw)
        out["h1_anova"].append(bool(by["avoid_p"].iloc[0] < ALPHA and by["avoid_mean"].idxmax() == low))
        # diff = mean(c) - mean(psi=0.001): psi=0.001 above c when negative.
        out["h1_tukey"].append(bool(((others["avoid_tukey_diff_vs_lowest"] < 0) & (others["avoid_tukey_p_vs_lowest"] < ALPHA)).all()))
        out["h2"].append(bool(by.loc[low, "p_mu1_positive"] >= 0.95))
        # diff = mean(RW) - mean(c): RW's movement above c when positive.
        out["h3"].append(bool(((robots["movement_tukey_diff_vs_rw"] > 0) & (robots["movement_tukey_p_vs_rw"] < ALPHA)).all()))
    return out


def sweep_power(per_seed: Any) -> dict[str, Any]:
    """Power at the paper's design from a sweep's seeds, each hypothesis with Wilson's 95 % interval."""
    det = sweep_detections(per_seed)
    out: dict[str, Any] = {"participants": PAPER_PARTICIPANTS, "seeds": int(per_seed["seed"].nunique())}
    for h, hits in det.items():
        k = sum(hits)
        lo, hi = wilson(k, len(hits))
        out[h] = {"power": k / len(hits), "low": lo, "high": hi, "detected": k}
    return out
