"""Social-navigation metrics of one task, from its samples as a_void is (docs/DATA.md).

The rows of a task, in tick order, are i = 0..n-1; frame j is the step from row j to j+1.

* A frame *continues* unless row j+1 has ``resumed``: across a pause the robot is put back
  home and time stood still, so such a frame adds no path, heading change or derivative.
* A *one-tick* frame continues and spans exactly one tick (no missed 50 ms period).
  Velocities are finite differences over one-tick frames only; an acceleration needs two
  consecutive one-tick frames and a jerk three, so no derivative spans a pause or a gap.

Distances are centre to centre. Where the robot is absent (NaN position: familiarization)
every robot and pair metric is NaN; a still robot (practice) has speed 0 and no path.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from experiments.data.schema import COLLISION_DISTANCE, MIN_FRAME_MOVE, TICK_SECONDS, ZONES

ArrayLike = npt.ArrayLike
NAN = math.nan
#: Slower than this a frame counts as stalled: 1 mm per tick, the step a_void ignores.
STALL_SPEED = MIN_FRAME_MOVE / TICK_SECONDS

AGENT_METRICS = ("path_efficiency", "speed_mean", "speed_max", "accel_max", "jerk_mean", "stalled_s", "heading_change")
PAIR_METRICS = ("min_distance", "share_intimate", "share_personal", "share_social", "min_ttc")
#: tasks.csv's navigation columns, in the order they are written.
TASK_METRICS = (*PAIR_METRICS, *(f"p_{m}" for m in AGENT_METRICS), *(f"r_{m}" for m in AGENT_METRICS))


def frame_masks(ticks: ArrayLike, resumed: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(continues, one_tick) per frame, from the rows' ticks and their ``resumed`` flags."""
    k = np.asarray(ticks, dtype=np.int64)
    r = np.asarray(resumed, dtype=bool)
    if k.shape != r.shape or k.ndim != 1:
        raise ValueError("ticks and resumed must be 1-D arrays of equal length")
    cont = ~r[1:]
    return cont, cont & (np.diff(k) == 1)


def _xy(x: ArrayLike, y: ArrayLike, n: int) -> np.ndarray:
    p = np.column_stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)])
    if p.shape != (n, 2):
        raise ValueError(f"positions must have one entry per row ({n}), got shape {p.shape}")
    return p


def derivatives(p: np.ndarray, one_tick: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity per frame, acceleration per pair and jerk per triple of consecutive frames.

    Shapes (n-1, 2), (n-2, 2), (n-3, 2); rows that would span a pause, a missed tick or a
    missing position are NaN.
    """
    v = np.diff(p, axis=0) / TICK_SECONDS
    v[~one_tick] = np.nan
    a = np.diff(v, axis=0) / TICK_SECONDS  # NaN wherever either velocity is
    j = np.diff(a, axis=0) / TICK_SECONDS
    return v, a, j


def _finite(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def _mean(values: np.ndarray) -> float:
    f = _finite(values)
    return float(f.mean()) if f.size else NAN


def _max(values: np.ndarray) -> float:
    f = _finite(values)
    return float(f.max()) if f.size else NAN


def path_efficiency(p: np.ndarray, cont: np.ndarray) -> float:
    """Straight-line distance over path length, summed over the pause-free stretches.

    Without a pause this is |p_last - p_first| / path length. A pause splits the task into
    stretches (the robot restarts from home), each contributing its own chord and length.
    NaN when the path is shorter than 1 mm (a still robot) or a position is missing.
    """
    if len(p) < 2 or not np.isfinite(p).all():
        return NAN
    steps = np.hypot(*np.diff(p, axis=0).T)
    length = float(steps[cont].sum())
    if length < MIN_FRAME_MOVE:
        return NAN
    breaks = np.flatnonzero(~cont)  # the stretch ends at row b, the next starts at b + 1
    starts = np.r_[0, breaks + 1]
    ends = np.r_[breaks, len(p) - 1]
    chords = np.hypot(*(p[ends] - p[starts]).T)
    return float(min(chords.sum() / length, 1.0))  # rounding can exceed 1 on a straight line


def heading_change(yaw: ArrayLike, cont: np.ndarray) -> float:
    """Sum of |wrap(yaw_{j+1} - yaw_j)| over continuing frames (NaN if none has both yaws).

    Body yaw rather than the direction of motion, as HuNavSim does, so that turning on
    the spot counts and standing still adds nothing. A missed tick is kept (it only
    coarsens the sum); the jump at a pause is not.
    """
    w = np.asarray(yaw, dtype=float)
    d = np.diff(w)
    d = (d + np.pi) % (2 * np.pi) - np.pi
    use = cont & np.isfinite(d)
    return float(np.abs(d[use]).sum()) if use.any() else NAN


def agent_metrics(x: ArrayLike, y: ArrayLike, yaw: ArrayLike, ticks: ArrayLike, resumed: ArrayLike) -> dict[str, float]:
    """The AGENT_METRICS of one agent over one task."""
    cont, one = frame_masks(ticks, resumed)
    p = _xy(x, y, len(cont) + 1)
    if not np.isfinite(p).any():
        return dict.fromkeys(AGENT_METRICS, NAN)
    v, a, j = derivatives(p, one)
    speed = np.hypot(*v.T)
    counted = np.isfinite(speed)
    return {
        "path_efficiency": path_efficiency(p, cont),
        "speed_mean": _mean(speed),
        "speed_max": _max(speed),
        "accel_max": _max(np.hypot(*a.T)),
        "jerk_mean": _mean(np.hypot(*j.T)),
        "stalled_s": float((speed[counted] < STALL_SPEED).sum() * TICK_SECONDS) if counted.any() else NAN,
        "heading_change": heading_change(yaw, cont),
    }


def time_to_collision(d: np.ndarray, w: np.ndarray, radius: float = COLLISION_DISTANCE) -> np.ndarray:
    """Per row: the smallest tau >= 0 with |d + w tau| = radius, NaN if the agents never get
    that close at constant velocities; 0 if they already are.

    ``d`` is the robot's position relative to the participant, ``w`` its relative velocity.
    """
    dd = np.einsum("ij,ij->i", d, d)
    ww = np.einsum("ij,ij->i", w, w)
    dw = np.einsum("ij,ij->i", d, w)
    disc = dw**2 - ww * (dd - radius**2)
    closing = (ww > 0) & (dw < 0) & (disc >= 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.where(closing, (-dw - np.sqrt(np.where(closing, disc, 0.0))) / np.where(closing, ww, 1.0), np.nan)
    tau = np.where(np.isfinite(ww), tau, np.nan)  # no velocity (after a pause): course unknown
    tau = np.where(dd <= radius**2, 0.0, tau)  # but being that close needs no velocity
    return np.where(np.isfinite(dd), tau, np.nan)


def pair_metrics(px: ArrayLike, py: ArrayLike, rx: ArrayLike, ry: ArrayLike, ticks: ArrayLike, resumed: ArrayLike) -> dict[str, float]:
    """The PAIR_METRICS of participant and robot over one task (NaN without a robot)."""
    cont, one = frame_masks(ticks, resumed)
    n = len(cont) + 1
    p, r = _xy(px, py, n), _xy(rx, ry, n)
    dist = np.hypot(*(r - p).T)
    seen = np.isfinite(dist)
    if not seen.any():
        return dict.fromkeys(PAIR_METRICS, NAN)
    out = {"min_distance": float(dist[seen].min())}
    for zone, bound in ZONES.items():
        out[f"share_{zone}"] = float((dist[seen] < bound).mean())
    vp, _, _ = derivatives(p, one)
    vr, _, _ = derivatives(r, one)
    # At row j+1, with the velocities of the frame that led there (the latest known).
    ttc = time_to_collision((r - p)[1:], vr - vp)
    out["min_ttc"] = _min_or_nan(ttc)
    return out


def _min_or_nan(values: np.ndarray) -> float:
    f = _finite(values)
    return float(f.min()) if f.size else NAN


def task_metrics(
    *,
    px: ArrayLike, py: ArrayLike, p_yaw: ArrayLike,
    rx: ArrayLike, ry: ArrayLike, r_yaw: ArrayLike,
    ticks: ArrayLike, resumed: ArrayLike,
) -> dict[str, float]:
    """All TASK_METRICS of one task, keyed by their tasks.csv column names."""
    out = pair_metrics(px, py, rx, ry, ticks, resumed)
    for prefix, (x, y, yaw) in (("p_", (px, py, p_yaw)), ("r_", (rx, ry, r_yaw))):
        for k, v in agent_metrics(x, y, yaw, ticks, resumed).items():
            out[prefix + k] = v
    return {k: out[k] for k in TASK_METRICS}
