"""Posterior-predictive figures of experiments/fitting/fit.py: the observed path beside paths
simulated from the fit (same seed, targets and robot), and the posterior's profiles."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from experiments.fitting.fit import C0_GRID, CLEAR_GRID, PSI_GRID, FitSettings, TrialFit
from experiments.simulation.resimulate import field_of, robot_of
from model.agents import SimulatedParticipant
from model.geometry import Pose
from model.params import State
from model.protocol import robot_seed, trial_targets
from model.robots import make_robot
from model.simulation import run_phase
from model.trial import PhaseRun


def draw_posterior(fit: TrialFit, k: int, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """k draws of (psi, c0, clearance) from the fit's joint posterior."""
    joint = fit.joint if fit.joint is not None else fit.posterior[None]
    flat = joint.ravel() / joint.sum()
    idx = rng.choice(flat.size, size=k, p=flat)
    h, i, j = np.unravel_index(idx, joint.shape)
    clear = CLEAR_GRID if fit.joint is not None else np.array([np.nan])
    return [(float(PSI_GRID[a]), float(C0_GRID[b]), float(clear[r])) for r, a, b in zip(h, i, j)]


def simulate_paths(
    trial: dict[str, Any], config: dict[str, Any], fit: TrialFit, draws: int, settings: FitSettings, seed: int = 0
) -> list[np.ndarray]:
    """The trial re-run with simulated participants drawn from the posterior (x, y per tick)."""
    field = field_of(config)
    cfg = robot_of(config, str(trial["condition"]), float(trial["robot_c0"]), float(trial["robot_a0"]))
    number, trial_seed = int(trial["trial"]), int(trial["seed"])
    rng = np.random.default_rng([seed, trial_seed])
    paths = []
    for psi, c0, r0 in draw_posterior(fit, draws, rng):
        a0 = settings.participant.initial.a
        person = settings.participant.model_copy(update={"psi": psi, "initial": State(c=c0, a=a0)})
        if r0 == r0:  # the clearance drawn with them (model/simulation.py draw_participant's rule)
            b = person.behaviour
            person = person.model_copy(
                update={"behaviour": b.model_copy(update={"personal_distance": r0, "min_distance": min(b.min_distance, r0)})}
            )
        p = SimulatedParticipant(person, Pose(*field.start), rng)
        robot = make_robot(cfg, field, np.random.default_rng(robot_seed(trial_seed, number)))
        res = run_phase(PhaseRun(trial_targets(trial_seed, field), field, robot, p.pose), p, max_task_ticks=1200)
        paths.append(np.array([(r.participant.x, r.participant.y) for r in res.records]))
    return paths


def trial_figure(rows: pd.DataFrame, fit: TrialFit, paths: list[np.ndarray], path: Path, title: str, field_wh: tuple[float, float]) -> None:
    fig, (ax, ap, ac) = plt.subplots(1, 3, figsize=(12, 3.8), gridspec_kw={"width_ratios": [1.6, 1, 1]})
    w, h = field_wh
    ax.add_patch(plt.Rectangle((-w / 2, -h / 2), w, h, fill=False, color="0.5"))
    for k, sim in enumerate(paths):
        ax.plot(sim[:, 0], sim[:, 1], color="tab:orange", lw=0.7, alpha=0.6, label="simulated from the fit" if k == 0 else None)
    ax.plot(rows["px"], rows["py"], color="k", lw=1.0, label="observed")
    ax.plot(rows["rx"], rows["ry"], color="0.6", lw=0.6, label="robot (observed)")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper center", ncol=3, frameon=False)
    ax.set_xticks([])
    ax.set_yticks([])
    mp, mc = fit.posterior.sum(axis=1), fit.posterior.sum(axis=0)
    for a, grid, m, lo, hi, name in (
        (ap, PSI_GRID, mp, fit.psi_lo, fit.psi_hi, "psi (per tick)"),
        (ac, C0_GRID, mc, fit.c0_lo, fit.c0_hi, "c0"),
    ):
        a.plot(grid, m / m.max(), color="tab:blue")
        a.axvspan(lo, hi, color="tab:blue", alpha=0.15, label="90 % interval")
        a.set_xlabel(name)
        a.set_yticks([])
        a.set_title("posterior (flat prior over the range)", fontsize=8)
        a.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_job(job: tuple[dict[str, Any], pd.DataFrame, dict[str, Any], TrialFit, int, Path]) -> Path:
    """One trial's figure (a process pool's unit of work): OUT/figures/fit-<id>-trial<N>.png."""
    trial, rows, config, fit, draws, folder = job
    settings = FitSettings()
    paths = simulate_paths(trial, config, fit, draws, settings)
    field = field_of(config)
    pid, number = trial["participant_id"], int(trial["trial"])
    title = (
        f"{pid} trial {number} ({trial['condition']}): psi {fit.psi:.4f} [{fit.psi_lo:.4f}, {fit.psi_hi:.4f}], "
        f"c0 {fit.c0:.2f} [{fit.c0_lo:.2f}, {fit.c0_hi:.2f}]"
    )
    out = folder / f"fit-{pid}-trial{number}.png"
    trial_figure(rows.sort_values("tick"), fit, paths, out, title, (field.width, field.height))
    return out


def recovery_figure(df: pd.DataFrame, fits: dict[tuple[str, int], TrialFit], path: Path, n_profiles: int = 5) -> Path:
    """`hai bench fit --figure`: fitted against true psi and c0 (90 % intervals), and the
    profile of psi's log posterior (maximised over c0) for trials spread over the true psi."""
    from experiments.fitting.fit import profile

    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8))
    for a, name, unit in ((axes[0], "psi", " (per tick)"), (axes[1], "c0", "")):
        lo, hi = df[name] - df[f"{name}_lo90"], df[f"{name}_hi90"] - df[name]
        a.errorbar(df[f"{name}_true"], df[name], yerr=[lo, hi], fmt="o", ms=3, lw=0.6, color="tab:blue", alpha=0.7)
        lim = [min(df[f"{name}_true"].min(), df[f"{name}_lo90"].min()), max(df[f"{name}_true"].max(), df[f"{name}_hi90"].max())]
        a.plot(lim, lim, color="0.5", lw=0.8)
        r = np.corrcoef(df[name], df[f"{name}_true"])[0, 1]
        a.set_title(f"{name}: r = {r:.2f} over {len(df)} trials", fontsize=9)
        a.set_xlabel(f"true {name}{unit}")
        a.set_ylabel(f"fitted {name} (mean, 90 % interval)")
    order = df.sort_values("psi_true")
    picks = order.iloc[np.linspace(0, len(order) - 1, n_profiles).round().astype(int)]
    for a, name, grid in ((axes[2], "psi", PSI_GRID), (axes[3], "c0", C0_GRID)):
        for i, row in enumerate(picks.itertuples(index=False)):
            f = fits.get((row.participant_id, int(row.trial)))
            if f is None:
                continue
            color = plt.cm.viridis(i / max(n_profiles - 1, 1))
            a.plot(grid, profile(f)[name], color=color, lw=1.0)
            a.axvline(getattr(row, f"{name}_true"), color=color, ls=":", lw=1.0)
        a.set_ylim(-8, 0.5)
        a.set_xlabel(name)
        a.set_ylabel("profile log posterior")
        a.set_title(f"{name}'s profile, {n_profiles} trials (dotted: truth)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
