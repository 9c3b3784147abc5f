"""The report's figures (docs/DATA.md, Output), drawn with matplotlib's Agg backend."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless; must precede pyplot

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from experiments.data.schema import is_pole_target

PARTICIPANT = "#1f5fa8"
ROBOT = "#e07b00"
TARGET = "#d62728"
GREY = "#8c8c8c"
PAPER = "#555555"


def to_png(fig: Figure, dpi: int = 110) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _poles(samples: pd.DataFrame) -> pd.DataFrame:
    p = samples[samples["target"].map(is_pole_target).astype(bool)]
    return p.groupby("target", sort=True)[["target_x", "target_y"]].first()


def _representative(tasks: pd.DataFrame, col: str) -> pd.Series | None:
    """The task whose measure is closest to the median of its group (a typical example)."""
    t = tasks.dropna(subset=[col])
    if t.empty:
        return None
    return t.loc[(t[col] - t[col].median()).abs().idxmin()]


def trajectories(samples: pd.DataFrame, tasks: pd.DataFrame, order: Sequence[str]) -> Figure:
    """Top-down example walks: one pole task (row 1) and one object task (row 2) per condition."""
    poles = _poles(samples)
    key = ["participant_id", "trial", "phase", "task"]
    s = samples[samples["phase"] == "trial"].set_index(key).sort_index()
    xs = np.r_[samples["px"].to_numpy(float), poles["target_x"].to_numpy(float)]
    ys = np.r_[samples["py"].to_numpy(float), poles["target_y"].to_numpy(float)]
    pad = 1.0
    xlim = (np.nanmin(xs) - pad, np.nanmax(xs) + pad)
    ylim = (np.nanmin(ys) - pad, np.nanmax(ys) + pad)
    n = max(len(order), 1)
    fig, axes = plt.subplots(2, n, figsize=(3.6 * n, 7.2), squeeze=False, sharex=True, sharey=True)
    for j, cond in enumerate(order):
        tc = tasks[tasks["condition"] == cond]
        for i, (kind, col) in enumerate((("pole", "a_void"), ("object", "path_length"))):
            ax = axes[i, j]
            ax.set_aspect("equal")
            ax.set_xlim(*xlim)
            ax.set_ylim(*ylim)
            ax.scatter(poles["target_x"], poles["target_y"], s=40, color=GREY, zorder=2)
            sel = tc[tc["target"].map(is_pole_target).astype(bool) == (kind == "pole")]
            ex = _representative(sel, col)
            if ex is None:
                ax.text(0.5, 0.5, "no task", transform=ax.transAxes, ha="center", color=GREY)
            else:
                r = s.loc[tuple(ex[k] for k in key)]
                ax.plot(r["rx"], r["ry"], color=ROBOT, lw=1.6, label="robot")
                ax.plot(r["px"], r["py"], color=PARTICIPANT, lw=1.8, label="participant")
                ax.plot(r["px"].iloc[0], r["py"].iloc[0], "o", color=PARTICIPANT, ms=5)
                ax.plot(r["rx"].iloc[0], r["ry"].iloc[0], "s", color=ROBOT, ms=5)
                ax.plot(r["px"].iloc[-1], r["py"].iloc[-1], "x", color=PARTICIPANT, ms=6, mew=1.5)
                ax.plot(r["rx"].iloc[-1], r["ry"].iloc[-1], "x", color=ROBOT, ms=6, mew=1.5)
                if kind == "pole":
                    ax.scatter([r["target_x"].iloc[0]], [r["target_y"].iloc[0]], s=80, color=TARGET, zorder=3)
                    value = f"a_void {ex['a_void']:.2f}"
                else:
                    ax.plot(r["target_x"].iloc[-1], r["target_y"].iloc[-1], "*", color=TARGET, ms=11, zorder=3)
                    value = f"walked {ex['path_length']:.1f} m"
                ax.set_title(f"{cond}: {kind}\n{ex['participant_id']} trial {ex['trial']} task {ex['task']}, {value}", fontsize=9)
            if j == 0:
                ax.set_ylabel("y [m]")
            if i == 1:
                ax.set_xlabel("x [m]")
            ax.grid(alpha=0.3)
            ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles.append(plt.Line2D([], [], marker="o", ls="", color=TARGET, label="target"))
    fig.legend(handles, labels + ["target"], loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.suptitle("Example trajectories (the task closest to its condition's median); circle/square = start, x = end", fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 1), h_pad=2.5)
    return fig


def per_condition(
    per_trial: pd.DataFrame, col: str, order: Sequence[str], ylabel: str, paper: Mapping[str, Mapping[str, Any]] | None = None
) -> Figure:
    """Per-trial values as points, our mean +- SD, and the paper's mean +- SD beside it."""
    fig, ax = plt.subplots(figsize=(1.5 * len(order) + 2.5, 4))
    rng = np.random.default_rng(0)  # jitter only; fixed so figures are reproducible
    for j, cond in enumerate(order):
        v = per_trial.loc[per_trial["condition"] == cond, col].dropna().to_numpy(float)
        if v.size:
            ax.scatter(j + rng.uniform(-0.12, 0.12, v.size), v, s=18, alpha=0.55, color=PARTICIPANT, lw=0)
            sd = v.std(ddof=1) if v.size > 1 else 0.0
            ax.errorbar(j + 0.22, v.mean(), yerr=sd, fmt="o", color="black", capsize=4, ms=6, label="ours: mean ± SD" if j == 0 else None)
        if paper and cond in paper:
            ax.errorbar(j + 0.36, paper[cond]["mean"], yerr=paper[cond]["sd"], fmt="D", mfc="white", color=PAPER, capsize=3, ms=5,
                        label="paper: mean ± SD" if j == 0 else None)  # fmt: skip
    ax.set_xticks(range(len(order)), [f"{c}\n(n={int((per_trial['condition'] == c).sum())})" for c in order])
    ax.set_ylabel(ylabel)
    ax.set_xlim(-0.5, len(order) - 0.3)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def avoid_vs_index(per_task: pd.DataFrame, curves: Mapping[str, Mapping[str, np.ndarray]], order: Sequence[str]) -> Figure:
    """a_void per movement index with the posterior mean line, its 95 % band and the 95 %
    posterior predictive interval for a new trial."""
    n = max(len(order), 1)
    fig, axes = plt.subplots(1, n, figsize=(3.3 * n, 3.6), squeeze=False, sharey=True)
    for j, cond in enumerate(order):
        ax = axes[0, j]
        d = per_task[per_task["condition"] == cond]
        ax.scatter(d["m"] + np.random.default_rng(j).uniform(-0.15, 0.15, len(d)), d["a_void"], s=10, alpha=0.45, color=PARTICIPANT, lw=0)
        c = curves.get(cond)
        if c is not None:
            ax.fill_between(c["m"], c["low"], c["high"], color="black", alpha=0.25, lw=0, label="95 % band of the mean")
            ax.plot(c["m"], c["mean"], color="black", lw=1.5, label="posterior mean")
            ax.plot(c["m"], c["pred_low"], color=GREY, ls="--", lw=1, label="95 % predictive")
            ax.plot(c["m"], c["pred_high"], color=GREY, ls="--", lw=1)
        ax.set_title(cond, fontsize=10)
        ax.set_xlabel("movement index m")
        ax.set_xticks(range(1, 11))
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("a_void")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def posterior_intervals(summary: Mapping[str, Mapping[str, float]], order: Sequence[str]) -> Figure:
    """mu1 and mu0 per condition: point = mean, thick red = 80 %, thin black = 95 %."""
    conds = [c for c in order if c in summary]
    fig, axes = plt.subplots(1, 2, figsize=(9, 0.55 * len(conds) + 1.8), squeeze=False)
    for ax, par, title in ((axes[0, 0], "mu1", "mu1 (slope per movement)"), (axes[0, 1], "mu0", "mu0 (intercept)")):
        for k, cond in enumerate(conds):
            s = summary[cond]
            y = len(conds) - 1 - k
            ax.plot([s[f"{par}_q025"], s[f"{par}_q975"]], [y, y], color="black", lw=1.2)
            ax.plot([s[f"{par}_q10"], s[f"{par}_q90"]], [y, y], color=TARGET, lw=5, solid_capstyle="butt")
            ax.plot(s[f"{par}_mean"], y, "o", color="black", ms=4.5, zorder=3)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
        if par == "mu1":
            ax.axvline(0, color=GREY, lw=1, ls=":")
        ax.set_yticks(range(len(conds)), list(reversed(conds)))
        ax.set_ylim(-0.6, len(conds) - 0.4)
        ax.set_title(title, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle("Posterior: point = mean, thick = 80 %, thin = 95 % interval", fontsize=10)
    fig.tight_layout()
    return fig
