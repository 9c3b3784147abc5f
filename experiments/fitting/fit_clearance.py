"""The clearance rule of the fitted participant (docs/FIT.md): the turn model/participant.py's
`_keep_clear` makes per heading, tabulated once per trial for every clearance of the grid and
for each side it may have chosen to pass the robot on (none yet, left, right), with headings
that walk into a wall within a second not counting, as the participant's."""

from __future__ import annotations

import numpy as np


def _wrap(a: np.ndarray | float) -> np.ndarray:
    a = np.asarray(a)
    return a - (2 * np.pi) * np.rint(a / (2 * np.pi))


def _offsets() -> np.ndarray:
    # The participant's own search order of headings (one definition, in model/).
    from model.participant import _OFFSETS

    return _OFFSETS


def side_offsets() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The search orders with no side chosen, having chosen left (+1), right (-1): model/participant.py's."""
    from model.participant import _OFFSETS, _ONE_SIDE

    return _OFFSETS, _ONE_SIDE, -_ONE_SIDE


def _reachable(bins: np.ndarray, goal: np.ndarray, grad: np.ndarray, w: float, K: float) -> np.ndarray:
    """Per scored row, the heading bins the wanted direction can take for some c in (-1, 1) and
    some clearance: `w goal + K c G` is a segment in c, so its heading sweeps the arc from its
    c = -1 end through the goal's (c = 0) to its c = +1 end. Two bins of margin each side."""
    gamma = np.arctan2(goal[:, 1], goal[:, 0])
    lo, hi = np.zeros(len(goal)), np.zeros(len(goal))
    for sign in (-1.0, 1.0):
        g1r, g1t, ux, uy = (grad[..., i] for i in range(4))
        vx = w * goal[:, 0] + sign * K * (g1r * ux - g1t * uy)
        vy = w * goal[:, 1] + sign * K * (g1r * uy + g1t * ux)
        rel = _wrap(np.arctan2(vy, vx) - gamma)  # (clearance, rows)
        lo, hi = np.minimum(lo, rel.min(axis=0)), np.maximum(hi, rel.max(axis=0))
    margin = 2 * (2 * np.pi / len(bins))
    d = _wrap(bins[None, :] - gamma[:, None])
    return (d >= lo[:, None] - margin) & (d <= hi[:, None] + margin)


def _clear_shifts(bins: np.ndarray, seen: list[tuple[float, ...]], speed: float, clears: np.ndarray, reach: np.ndarray,
                  offsets: np.ndarray | None = None, walls: tuple[float, float] | None = None) -> np.ndarray:  # fmt: skip
    """Per clearance r0, scored row and heading bin, the turn the clearance rule makes
    (model/participant.py `_keep_clear`'s search along `offsets`, by default 0, +2.5, -2.5, ...
    deg: the first heading whose passing distance is at least r0, else the one passing
    farthest), as an index into `offsets` (0: the heading is kept): shape (r0, scored rows,
    bins). `seen` rows: the robot's relative x, y, its seen velocity, and (with `walls`, the
    half width and height a body may reach) the participant's x, y."""
    offsets = _offsets() if offsets is None else offsets
    n = len(bins)
    if not seen:
        return np.zeros((len(clears), 0, n), np.uint8)
    cols = (np.arange(n)[:, None] + np.rint(offsets / (2 * np.pi / n)).astype(int)[None, :]) % n
    rel = np.array(seen)
    # Passing distance per row and absolute heading bin at the robot's seen velocity.
    wx = rel[:, 2:3] - speed * np.cos(bins)[None, :]
    wy = rel[:, 3:4] - speed * np.sin(bins)[None, :]
    w2 = np.maximum(wx * wx + wy * wy, 1e-12)
    tt = np.maximum(-(rel[:, 0:1] * wx + rel[:, 1:2] * wy) / w2, 0.0)
    mpd = np.hypot(rel[:, 0:1] + wx * tt, rel[:, 1:2] + wy * tt)
    if walls is not None:
        # A heading that walks into a wall within a second passes nothing (the participant's rule).
        inside = (np.abs(rel[:, 4:5] + speed * np.cos(bins)[None, :]) < walls[0]) & (
            np.abs(rel[:, 5:6] + speed * np.sin(bins)[None, :]) < walls[1]
        )
        mpd = np.where(inside, mpd, 0.0)
    # Only reachable (row, bin) pairs the largest clearance turns away from are searched, once
    # for all r0: the first offset reaching r0 is where the running maximum along the search does.
    ri, bi = np.nonzero((mpd < clears.max()) & reach)
    first = np.empty((len(clears), len(ri)), int)
    far = np.empty(len(ri), int)
    todo = np.arange(len(ri))
    for width in (17, len(offsets)):  # the near offsets settle most pairs; the rest get the whole search
        for k0 in range(0, len(todo), 8192):
            sl = todo[k0 : k0 + 8192]
            m = mpd[ri[sl, None], cols[bi[sl], :width]]
            far[sl] = np.argmax(m, axis=1)
            run = np.maximum.accumulate(m, axis=1)
            for j, r0 in enumerate(clears):
                first[j, sl] = (run < r0).sum(axis=1)
        todo = todo[first[:, todo].max(axis=0) >= width]
    out = np.zeros((len(clears), len(rel), n), np.uint8)  # index into the search's offsets; 0: keep
    for j, r0 in enumerate(clears):
        turn = mpd[ri, bi] < r0
        out[j, ri[turn], bi[turn]] = np.where(first[j] < len(offsets), first[j], far)[turn]
    return out
