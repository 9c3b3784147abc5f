"""Per-tick histories in fixed memory: numpy rings written in full at their first row.

A deque of Python floats or tuples grows by tens of bytes a tick until it reaches its
cap, which a load test reads as a leak (50 sessions x 20 Hz) and which lengthens every
full garbage collection. A ring costs its whole size at its first row and nothing after;
a session that never ticks (a bot through the study link, a participant at consent)
costs nothing.
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np


class Ring:
    """The last `capacity` rows of `width` floats, oldest first when read.

    Rows wait in a short list and go into the array `BATCH` at a time: one numpy
    assignment per row was a twentieth of the server's CPU per participant (four rings a
    tick), and a slice assignment costs little more than one row's."""

    BATCH = 32

    def __init__(self, capacity: int, width: int = 1):
        self._shape = (capacity, width)
        self._buf = np.empty((0, width))
        self._next = 0
        self._count = 0
        self._waiting: list[float | tuple[float, ...]] = []

    def append(self, row: float | tuple[float, ...]) -> None:
        self._waiting.append(row)
        if len(self._waiting) >= self.BATCH:
            self._flush()

    def _flush(self) -> None:
        rows = self._waiting
        if not rows:
            return
        self._waiting = []
        if not len(self._buf):
            # np.full writes every page now: np.zeros would only map them, and RSS would
            # still grow as the ring fills.
            self._buf = np.full(self._shape, np.nan)
        cap = len(self._buf)
        block = np.asarray(rows, dtype=float).reshape(len(rows), -1)[-cap:]
        n = len(block)
        first = min(n, cap - self._next)
        self._buf[self._next : self._next + first] = block[:first]
        self._buf[: n - first] = block[first:]
        self._next = (self._next + n) % cap
        self._count = min(self._count + n, cap)

    def __len__(self) -> int:
        return min(self._count + len(self._waiting), self._shape[0])

    def clear(self) -> None:
        self._next = self._count = 0
        self._waiting = []

    def array(self) -> np.ndarray:
        self._flush()
        if self._count < len(self._buf):
            return self._buf[: self._count]
        return np.roll(self._buf, -self._next, axis=0)

    def __iter__(self) -> Iterator[tuple[float, ...]]:
        return (tuple(r) for r in self.array().tolist())

    def quantile(self, q: float) -> float | None:
        """The q-quantile of the first column (nearest rank below), None when empty."""
        self._flush()
        if not self._count:
            return None
        data = np.sort(self._buf[: self._count, 0])
        return float(data[min(self._count - 1, int(q * self._count))])


#: The tick lateness histogram's bucket bounds (ms): 5 ms is the tick's budget, 25 ms half
#: a period (the monitor's red line, app/web/admin.py), 50 ms a missed tick.
TICK_LATE_BOUNDS_MS = (0.5, 1.0, 2.0, 5.0, 10.0, 25.0, 50.0)


class CountingRing(Ring):
    """A one-column Ring that also counts every value it was ever given into fixed
    buckets (value <= bound), for a Prometheus histogram (app/web/metrics.py): those counts
    only grow, so `clear` (a benchmark's reset) empties the ring and keeps them."""

    def __init__(self, capacity: int, bounds: Sequence[float]):
        super().__init__(capacity)
        self.bounds = tuple(sorted(bounds))
        self.bucket_counts = [0] * (len(self.bounds) + 1)  # the last one: above every bound
        self.count = 0
        self.total = 0.0

    def append(self, row: float | tuple[float, ...]) -> None:
        super().append(row)
        value = row if isinstance(row, float) else float(row[0])
        self.bucket_counts[bisect_left(self.bounds, value)] += 1
        self.count += 1
        self.total += value


@dataclass
class Trails:
    """The monitor's last ~60 s, one entry per tick, in fixed memory."""

    maxlen: int
    participant: Ring = field(init=False)
    robot: Ring = field(init=False)
    state: Ring = field(init=False)  # t, c, a, est_c, est_a

    def __post_init__(self) -> None:
        self.participant = Ring(self.maxlen, 2)
        self.robot = Ring(self.maxlen, 2)
        self.state = Ring(self.maxlen, 5)

    def clear(self) -> None:
        self.participant.clear()
        self.robot.clear()
        self.state.clear()
