"""The paper's simulation figures: Fig. 2 (behaviour from a grid of states), Figs. 8-9 (docs/MODEL.md).

Fig. 8: a rejecting participant (negative psi) walks from the upper-left pole to the
lower-right one, past the robot at home. Fig. 9: a participant with state 0.5 walks to
the object the robot holds. One panel per condition. Model robots and the participant
are noise-free, so their runs are deterministic; the random walker is random by
definition, so its numbers are means over `rw_runs` seeds and its panel shows the first.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments.data.measures import a_void, path_length
from experiments.data.schema import RW
from experiments.simulation.simulate import PAPER_CONDITIONS, robot_config
from model.agents import ModelRobot, SimulatedParticipant, StillRobot
from model.geometry import Pose
from model.params import DT, FieldConfig, ParticipantConfig, State
from model.robots import ModelRobotConfig, make_robot
from model.simulation import PhaseResult, run_phase, simulate_pair
from model.tasks import OBJECT, POLE, parse_target, pole_target
from model.trial import PhaseRun

FIELD = FieldConfig()
REJECT_START = Pose(-6.4, 3.5, 0.0)  # beside pole 2, facing +x
REJECT_TARGET = pole_target(3)  # the lower-right pole: the straight path passes the robot
APPROACH_START = Pose(-6.4, 0.0, 0.0)
REJECTING = ParticipantConfig(psi=-0.01, initial=State(c=-0.3, a=-0.3))
APPROACHING = ParticipantConfig(psi=0.0, initial=State(c=0.5, a=0.5), approach_state=State(c=0.5, a=0.5))
P_COLOUR, R_COLOUR = "#1f5fbf", "#c8102e"


@dataclass
class Run:
    result: PhaseResult
    px: np.ndarray
    py: np.ndarray
    rx: np.ndarray
    ry: np.ndarray

    @property
    def a_void(self) -> float:
        tx = np.array([r.target_xy[0] for r in self.result.records])
        ty = np.array([r.target_xy[1] for r in self.result.records])
        return a_void(self.px, self.py, tx, ty)

    @property
    def path_length(self) -> float:
        return path_length(self.px, self.py)


def run_scene(cond: str, person: ParticipantConfig, start: Pose, target: str, seed: int = 0) -> Run:
    rng = np.random.default_rng(seed)
    robot = make_robot(robot_config(cond), FIELD, rng)
    participant = SimulatedParticipant(person, start, rng)
    res = run_phase(PhaseRun([target], FIELD, robot, start), participant)
    recs = res.records
    return Run(
        res,
        # Logged rows only, as the analysis sees them (a_void's frames (docs/DATA.md) are between rows).
        np.array([r.participant.x for r in recs]),
        np.array([r.participant.y for r in recs]),
        np.array([r.robot.x for r in recs]),
        np.array([r.robot.y for r in recs]),
    )


def _field_axes(ax: plt.Axes) -> None:
    hx, hy = FIELD.width / 2, FIELD.height / 2
    ax.add_patch(plt.Rectangle((-hx, -hy), 2 * hx, 2 * hy, fill=False, lw=1.5, color="0.3"))
    for k, (x, y) in FIELD.poles.items():
        ax.plot(x, y, "o", color="0.35", ms=6)
        ax.annotate(str(k), (x, y), textcoords="offset points", xytext=(6, 4), fontsize=7, color="0.35")
    ax.set_xlim(-hx - 0.3, hx + 0.3)
    ax.set_ylim(-hy - 0.3, hy + 0.3)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)


def _arrows(ax: plt.Axes, xs: np.ndarray, ys: np.ndarray, yaws: np.ndarray, colour: str, every: int = 20) -> None:
    idx = np.arange(0, len(xs), every)
    ax.quiver(xs[idx], ys[idx], np.cos(yaws[idx]), np.sin(yaws[idx]), color=colour, scale=28, width=0.004, alpha=0.8)


def panel_title(cond: str, entry: dict[str, Any]) -> str:
    """A panel's caption from its simulation.json entry: the figure, stdout and the json agree."""
    text = f"{cond}\na_void {entry['a_void']:.3f}, path {entry['path_length']:.2f} m"
    if entry["runs"] > 1:
        text += f"\n(mean of {entry['runs']} runs; run 1 drawn)"
    return text


def scenario_figure(runs: dict[str, Run], titles: dict[str, str], title: str, target: str, path: Path) -> None:
    fig, axes = plt.subplots(2, len(runs), figsize=(4.2 * len(runs), 6.4), gridspec_kw={"height_ratios": [1.35, 1]})
    for col, (cond, run) in enumerate(runs.items()):
        ax = axes[0, col]
        _field_axes(ax)
        recs = run.result.records
        goal = parse_target(target)
        if goal.kind is POLE:
            ax.plot(*goal.position(FIELD, None), "o", color="red", ms=9, zorder=5)
        ax.plot(run.px, run.py, color=P_COLOUR, lw=1.6, label="participant")
        ax.plot(run.rx, run.ry, color=R_COLOUR, lw=1.6, label="robot")
        _arrows(
            ax,
            np.array([r.participant.x for r in recs]),
            np.array([r.participant.y for r in recs]),
            np.array([r.participant.yaw for r in recs]),
            P_COLOUR,
        )
        _arrows(ax, run.rx, run.ry, np.array([r.robot.yaw for r in recs]), R_COLOUR)
        ax.set_title(titles[cond], fontsize=9)
        if col == 0:
            ax.legend(fontsize=7, loc="lower left")
        ax2 = axes[1, col]
        t = np.arange(len(recs)) * DT
        ps = np.array(run.result.participant_states)
        ax2.plot(t, ps[:, 0], color=P_COLOUR, lw=1.4, label="participant c")
        ax2.plot(t, ps[:, 1], color=P_COLOUR, lw=1.4, ls="--", label="participant a")
        if recs[0].robot_state is not None:
            rs = np.array([r.robot_state for r in recs])
            ax2.plot(t, rs[:, 0], color=R_COLOUR, lw=1.4, label="robot c")
            ax2.plot(t, rs[:, 1], color=R_COLOUR, lw=1.4, ls="--", label="robot a")
        else:
            ax2.text(0.5, 0.9, "random walker: no internal state", transform=ax2.transAxes, ha="center", fontsize=8)
        ax2.set_ylim(-1.08, 1.08)
        ax2.axhline(0, color="0.8", lw=0.8)
        ax2.set_xlabel("time (s)", fontsize=8)
        ax2.tick_params(labelsize=7)
        if col == 0:
            ax2.set_ylabel("internal state", fontsize=8)
            ax2.legend(fontsize=6.5, loc="lower left", ncol=2)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def behaviour_grid_figure(path: Path, levels: tuple[float, ...] = (0.8, 0.0, -0.8), seconds: float = 12.0) -> None:
    """Fig. 2: agent A's path toward a still agent B for a grid of A's states (c, a)."""
    n = len(levels)
    fig, axes = plt.subplots(n, n, figsize=(3.0 * n, 3.0 * n), sharex=True, sharey=True)
    other = Pose(0.0, 0.0, math.pi)  # B at the origin, facing A's side of the plane
    for i, c in enumerate(levels):
        for j, a in enumerate(levels):
            agent = ModelRobot(
                ModelRobotConfig(psi=0.0, initial=State(c=c, a=a), behaviour=REJECTING.behaviour), Pose(-3.0, -1.0, math.pi / 2)
            )
            poses = simulate_pair(agent, StillRobot(other), int(seconds / DT))
            ax = axes[i, j]
            ax.plot(poses[:, 0, 0], poses[:, 0, 1], color=P_COLOUR, lw=1.5)
            _arrows(ax, poses[:, 0, 0], poses[:, 0, 1], poses[:, 0, 2], P_COLOUR, every=25)
            ax.plot(*poses[0, 0, :2], "o", color=P_COLOUR, ms=4)
            ax.plot(0, 0, "s", color=R_COLOUR, ms=7)
            ax.quiver([0], [0], [math.cos(other.yaw)], [math.sin(other.yaw)], color=R_COLOUR, scale=12, width=0.01)
            ax.set_xlim(-6, 2)
            ax.set_ylim(-4, 4)
            ax.set_aspect("equal")
            ax.set_title(f"c = {c:+.1f}, a = {a:+.1f}", fontsize=9)
            ax.tick_params(labelsize=7)
    fig.suptitle(f"Behaviour generated by f from internal states (A: blue, {seconds:.0f} s; B: red, still)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_figures(out: str | Path, rw_runs: int = 20) -> dict:
    """Write fig2.png, fig8_reject.png, fig9_approach.png and simulation.json into `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    behaviour_grid_figure(out / "fig2_behaviour.png")
    summary: dict[str, dict[str, dict[str, Any]]] = {"reject": {}, "approach": {}}
    for kind, person, start, target, fname, title in [
        ("reject", REJECTING, REJECT_START, REJECT_TARGET, "fig8_reject.png",
         "Fig. 8: a rejecting participant (psi = -0.01) walks to a pole past the robot"),
        ("approach", APPROACHING, APPROACH_START, OBJECT.target().label, "fig9_approach.png",
         "Fig. 9: a participant with state 0.5 walks to the object the robot holds"),
    ]:  # fmt: skip
        shown: dict[str, Run] = {}
        titles: dict[str, str] = {}
        for cond in PAPER_CONDITIONS:
            # The model robots are deterministic here; the random walker is averaged over runs.
            runs = [run_scene(cond, person, start, target, seed) for seed in range(rw_runs if cond == RW else 1)]
            shown[cond] = runs[0]
            entry: dict[str, Any] = {
                "a_void": float(np.mean([r.a_void for r in runs])),
                "path_length": float(np.mean([r.path_length for r in runs])),
                "runs": len(runs),
            }
            if kind == "reject":
                final = runs[0].result.records[-1].robot_state
                entry["robot_c_final"] = None if final is None else float(final[0])
            titles[cond] = entry["panel_title"] = panel_title(cond, entry)
            summary[kind][cond] = entry
        scenario_figure(shown, titles, title, target, out / fname)
    (out / "simulation.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
