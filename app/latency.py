"""Tick-lateness samples in fixed memory: a numpy ring allocated once.

A deque of Python floats grows by ~40 bytes a tick until it reaches its cap, which a
5-minute load test reads as a leak (50 sessions x 20 Hz); the ring costs its full size
at creation and nothing after.
"""

from __future__ import annotations

import numpy as np


class LatencyRing:
    def __init__(self, capacity: int):
        # np.full writes every page now: np.zeros would only map them, and RSS would still
        # grow as the ring fills.
        self._buf = np.full(capacity, np.nan)
        self._next = 0
        self._count = 0

    def append(self, value_ms: float) -> None:
        self._buf[self._next] = value_ms
        self._next = (self._next + 1) % self._buf.size
        self._count = min(self._count + 1, self._buf.size)

    def __len__(self) -> int:
        return self._count

    def clear(self) -> None:
        self._next = self._count = 0

    def quantile(self, q: float) -> float | None:
        """The q-quantile of the kept samples (nearest rank below), None when empty."""
        if not self._count:
            return None
        data = np.sort(self._buf[: self._count])
        return float(data[min(self._count - 1, int(q * self._count))])
