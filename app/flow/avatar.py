"""The participant's avatar: held input stamped on the server clock, and walking between changes.

Times are the server's monotonic clock in seconds. Nothing here keeps time itself: the
live side says when the input changed and up to when to integrate.

The page draws the same walk from the same input every display frame (static/client/
kinematics.js follows `integrate` step for step, with the constants of app/scene.py): the
held input becomes strides (`strides`), which model/'s `walk` moves through the field.
An input change reaches the server one network delay after it happened; it is stamped at
the time it happened on the page (clocks aligned by app/live/keysocket.py), so when it
arrives after the tick it belonged to, the next tick re-integrates from a checkpoint
before it (`KeyInput.rewind_from`): the logged pose then agrees with the drawn one again,
and only the rows inside that one delay differ.

The page's socket puts each change in `KeyInput.inbox` as it comes; the tick applies them
(`period`), in their order, as does every other reader of the input (`settle`). So between
two ticks nothing of the flow changes under the socket, and the tick sees what a replay of
the same messages would.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field as dc_field
from typing import NamedTuple

from app.scene import MAX_SUBSTEP
from model.field import Stride, walk
from model.geometry import Pose
from model.params import FieldConfig

XY = tuple[float, float]


class Held(NamedTuple):
    """What moves the avatar: held movement keys, and an analog stick (gamepad, treadmill,
    a headset's controller) as fractions of the keyboard's speeds."""

    keys: str = ""
    fwd: float = 0.0  # -1 (back at back_speed) .. 1 (forward at walk_speed)
    turn: float = 0.0  # -1 (right) .. 1 (left, counter-clockwise) at turn_speed


NOTHING = Held()
HeldLike = Held | str


def as_held(h: HeldLike) -> Held:
    return Held(h) if isinstance(h, str) else h


def keys_motion(keys: str, field: FieldConfig) -> tuple[float, float]:
    """(forward m/s, turn rad/s) for a held-key set: opposite keys cancel."""
    fwd = (field.walk_speed if "W" in keys else 0.0) - (field.back_speed if "S" in keys else 0.0)
    if "W" in keys and "S" in keys:
        fwd = 0.0
    turn = (field.turn_speed if "A" in keys else 0.0) - (field.turn_speed if "D" in keys else 0.0)
    return fwd, turn


def motion(held: HeldLike, field: FieldConfig) -> tuple[float, float]:
    """(forward m/s, turn rad/s): keys and stick together, never faster than the keyboard."""
    h = as_held(held)
    fwd, turn = keys_motion(h.keys, field)
    if h.fwd or h.turn:
        fwd += h.fwd * (field.walk_speed if h.fwd > 0 else field.back_speed)
        turn += h.turn * field.turn_speed
        fwd = min(max(fwd, -field.back_speed), field.walk_speed)
        turn = min(max(turn, -field.turn_speed), field.turn_speed)
    return fwd, turn


def strides(
    keys: HeldLike, events: Sequence[tuple[float, HeldLike]], t0: float, t1: float, field: FieldConfig
) -> tuple[list[Stride], Held]:
    """The walking from t0 to t1 under input changes `events` (time, held) sorted by time, as
    sub-steps of at most MAX_SUBSTEP s; and what is held at t1. Events at or before t0 apply
    from t0."""
    t = t0
    held = as_held(keys)
    out: list[Stride] = []
    marks: list[tuple[float, Held | None]] = [(min(max(te, t0), t1), as_held(k)) for te, k in events if te <= t1]
    marks.append((t1, None))
    for te, k in marks:
        span = te - t
        if span > 0:
            fwd, turn = motion(held, field)
            if fwd or turn:
                n = max(1, math.ceil(span / MAX_SUBSTEP - 1e-9))
                h = span / n
                out.extend(Stride(t + (i + 1) * h, fwd * h, turn * h) for i in range(n))
        t = max(t, te)
        if k is not None:
            held = k
    return out, held


def integrate(
    pose: Pose, keys: HeldLike, events: Sequence[tuple[float, HeldLike]], t0: float, t1: float, field: FieldConfig, robot_xy: XY | None
) -> tuple[Pose, Held]:
    """The avatar from t0 to t1 under input changes `events` (`strides`, walked by model/'s
    `walk`): the pose at t1 and what is held at t1."""
    steps, held = strides(keys, events, t0, t1, field)
    return walk(pose, steps, field, robot_xy)[0], held


class Period(NamedTuple):
    """One tick's walking, for model/'s step to carry out, and the input the tick's row logs."""

    start: Pose  # the avatar at the tick's start (after a rewind, re-integrated to there)
    strides: list[Stride]  # the tick's walking from there
    keys: str  # held for some time during the tick
    stick: Held  # held at its end
    late: bool = False  # a change stamped before the tick was put where it happened (a rewind)


class Change(NamedTuple):
    """An input change as the page's socket heard it, waiting in `KeyInput.inbox`."""

    t: float  # when it happened, on the server's clock
    seq: int  # the page's number for it
    keys: str | None  # the movement keys now held; None: the stick moved
    fwd: float = 0.0
    turn: float = 0.0


@dataclass(frozen=True)
class Checkpoint:
    """The avatar at a tick boundary, and the robot it was blocked by until the next one."""

    t: float
    pose: Pose
    held: Held
    robot_xy: XY | None


@dataclass
class KeyInput:
    """Held input and its changes since the last tick, stamped on the server clock.

    `history` keeps the last ticks' starting points and `applied` the changes integrated
    since the oldest of them, so that a change that arrives late (stamped before `since`)
    can still be put where it happened (`rewind_from`)."""

    held: Held = NOTHING  # as of `since`
    since: float = 0.0
    events: list[tuple[float, Held]] = dc_field(default_factory=list)
    last_event: float = 0.0
    rewind_window: float = 0.0  # s: how far back a late change may be stamped
    history: list[Checkpoint] = dc_field(default_factory=list)
    applied: list[tuple[float, Held]] = dc_field(default_factory=list)
    # The page numbers its input changes: `acked` is the last one integrated into the pose
    # (what the page re-predicts from), `heard_seqs` those not yet.
    acked: int = 0
    heard_seqs: list[tuple[float, int]] = dc_field(default_factory=list)
    # Changes as they came from the page, not yet applied (the module's docstring).
    inbox: deque[Change] = dc_field(default_factory=deque)

    def __post_init__(self) -> None:
        self.held = as_held(self.held)

    def settle(self) -> None:
        """Apply the changes waiting in the inbox, in the order they came."""
        while self.inbox:
            c = self.inbox.popleft()
            if c.keys is not None:
                self._key_change(c.keys, c.t, c.seq)
            else:
                self._stick_change(c.fwd, c.turn, c.t, c.seq)

    def earliest(self) -> float:
        """The earliest time a change may be stamped at now."""
        floor = self.since
        if self.history:
            floor = max(self.history[0].t, self.since - self.rewind_window)
        return max(floor, self.last_event)

    def change(self, keys: HeldLike, t: float) -> None:
        t = max(t, self.earliest())
        self.last_event = t
        self.events.append((t, as_held(keys)))

    def heard(self, seq: int, t: float) -> None:
        """The page's input change number `seq`, stamped at `t` (clamped as `change` clamps)."""
        if seq > self.acked:
            self.heard_seqs.append((max(t, self.earliest()), seq))

    def key_change(self, keys: str, t: float, seq: int = 0) -> None:
        """The page's input change `seq` at t: the movement keys now held (a change if they differ)."""
        self.settle()
        self._key_change(keys, t, seq)

    def stick_change(self, fwd: float, turn: float, t: float, seq: int = 0) -> None:
        """The page's input change `seq` at t: the stick now (a change if it moved)."""
        self.settle()
        self._stick_change(fwd, turn, t, seq)

    def _key_change(self, keys: str, t: float, seq: int) -> None:
        now = self.current()
        if keys != now.keys:
            self.change(now._replace(keys=keys), t)
        self.heard(seq, t)

    def _stick_change(self, fwd: float, turn: float, t: float, seq: int) -> None:
        now = self.current()
        if (fwd, turn) != (now.fwd, now.turn):
            self.change(now._replace(fwd=fwd, turn=turn), t)
        self.heard(seq, t)

    def current(self) -> Held:
        return self.events[-1][1] if self.events else self.held

    def held_during(self, t1: float) -> str:
        """Keys held for some time in (since, t1]: the `keys` column of the tick ending at t1.

        A key whose release reached us stamped at or before `since` was not held in this
        period, so only spans of positive length count.
        """
        letters: set[str] = set()
        t, k = self.since, self.held.keys
        for te, nk in self.events:
            if te > t1:
                break
            if te > t:
                letters |= set(k)
            t, k = max(t, te), nk.keys
        if t1 > t or not letters:
            letters |= set(k)
        return "".join(c for c in "WASD" if c in letters)

    def stick_at(self, t1: float) -> Held:
        """What is held at t1 (the stick columns of the tick ending at t1)."""
        h = self.held
        for te, nk in self.events:
            if te > t1:
                break
            h = nk
        return h

    def rewind_from(self) -> Checkpoint | None:
        """The checkpoint to integrate from when a change arrived stamped before `since`."""
        late = [te for te, _ in self.events if te < self.since]
        if not late or not self.history:
            return None
        first = min(late)
        start = None
        for cp in self.history:
            if cp.t <= first:
                start = cp
        return start if start is not None else self.history[0]

    def replay_events(self, cp: Checkpoint) -> list[tuple[float, Held]]:
        """Every change after `cp`, in time order: those integrated already and the new ones."""
        merged = [(te, k) for te, k in self.applied if te > cp.t] + self.events
        return sorted(merged, key=lambda e: e[0])

    def advance(self, t1: float, held_at_t1: HeldLike, checkpoint: Checkpoint | None = None) -> None:
        """The tick ending at t1 is integrated; `checkpoint` (the tick's start) is kept for rewinds."""
        if checkpoint is not None and self.rewind_window > 0:
            self.history = [cp for cp in self.history if cp.t < checkpoint.t] + [checkpoint]
            self.history = [cp for cp in self.history if cp.t >= t1 - self.rewind_window - 1e-9]
            keep = self.history[0].t if self.history else t1
            self.applied = [(te, k) for te, k in self.applied if te > keep] + [(te, k) for te, k in self.events if te <= t1]
        self.events = [(te, k) for te, k in self.events if te > t1]
        self.held = as_held(held_at_t1)
        self.since = t1
        done = [seq for te, seq in self.heard_seqs if te <= t1]
        if done:
            self.acked = max(self.acked, *done)
            self.heard_seqs = [(te, seq) for te, seq in self.heard_seqs if te > t1]

    def plan(self, pose: Pose, t: float, field: FieldConfig, robot_xy: XY | None) -> tuple[Pose, list[Stride], bool]:
        """The tick ending at t, from `pose` at `since`: where it starts and its strides. A
        change that arrived late (stamped before this tick) is put where it happened: the
        ticks since the checkpoint before it are walked again, each with the robot that
        blocked it then, to a new start. The flag says whether it was (the tick's step is
        then not one tick's walking)."""
        start = Checkpoint(self.since, pose, self.held, robot_xy)
        cp = self.rewind_from()
        if cp is None:
            steps, held = strides(self.held, self.events, self.since, t, field)
            self.advance(t, held, start)
            return pose, steps, False
        events = self.replay_events(cp)
        segments = [c for c in self.history if c.t >= cp.t]
        pose, held = cp.pose, cp.held
        rebuilt: list[Checkpoint] = [c for c in self.history if c.t < cp.t]
        for i, c in enumerate(segments):
            end = segments[i + 1].t if i + 1 < len(segments) else start.t
            seg = [(te, h) for te, h in events if (c.t <= te if i == 0 else c.t < te) and te <= end]
            rebuilt.append(c if i == 0 else Checkpoint(c.t, pose, held, c.robot_xy))
            pose, held = integrate(pose, held, seg, c.t, end, field, c.robot_xy)
        here = Checkpoint(start.t, pose, held, robot_xy)
        steps, held = strides(held, [(te, h) for te, h in events if start.t < te <= t], start.t, t, field)
        self.history = rebuilt
        self.applied = [(te, h) for te, h in events if te <= self.since]
        self.events = [(te, h) for te, h in events if te > self.since]
        self.advance(t, held, here)
        return here.pose, steps, True

    def period(self, pose: Pose, t: float, field: FieldConfig, robot_xy: XY | None) -> Period:
        """The tick ending at t, for model/'s step and the row: the changes in the inbox
        applied, the keys held during it and the stick at its end, where it starts and its
        strides (`plan`)."""
        self.settle()
        keys, stick = self.held_during(t), self.stick_at(t)
        start, steps, late = self.plan(pose, t, field, robot_xy)
        return Period(start, steps, keys, stick, late)

    def reset(self, t: float) -> None:
        self.held, self.since, self.events, self.last_event = NOTHING, t, [], t
        self.history, self.applied = [], []
        if self.heard_seqs:  # a pause lets go of everything: what was heard is settled
            self.acked = max(self.acked, *(seq for _, seq in self.heard_seqs))
            self.heard_seqs = []

    def forget_history(self) -> None:
        """A jump the input did not make (a new phase, a resume): no rewind across it."""
        self.history, self.applied = [], []
