"""Tick slots, every tick's lateness, and the rate limiters (the loop waits for its deadlines in app/live/session.py)."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

from app.live.rings import TICK_LATE_BOUNDS_MS, CountingRing
from model.params import DT

SLOTS = 50  # 1 ms slots of the 50 ms period: 5 ms slots (10) saved 14 % CPU at 100 participants but made tick lateness p99 14 ms


def free_slot(now: float, running_starts: Iterable[float]) -> float:
    """The first tick time, within 50 ms of now, in the least used slot of the period.

    Sessions whose ticks fall in the same slot wait for each other; spreading them over
    the period keeps every tick close to its deadline with many participants.
    `running_starts` are the first tick times of the phases ticking now.
    """
    width = DT / SLOTS
    used = [0] * SLOTS
    for t0 in running_starts:
        used[int((t0 % DT) / width) % SLOTS] += 1
    here = int(now / width) % SLOTS
    best = min(range(SLOTS), key=lambda b: (used[b], (b - here) % SLOTS))
    return (math.floor(now / width) + (best - here) % SLOTS) * width + 0.0005


@dataclass
class TickStats:
    """Every tick's lateness on this server (`hai bench server` reads and resets it)."""

    lateness_ms: CountingRing = field(default_factory=lambda: CountingRing(500_000, TICK_LATE_BOUNDS_MS))
    missed: int = 0
    ticks: int = 0

    def reset(self) -> None:
        self.lateness_ms.clear()
        self.missed = 0
        self.ticks = 0


class TokenBucket:
    """Per-connection rate limit: `rate` messages/s sustained, `burst` at once."""

    def __init__(self, rate: float, burst: int):
        self.rate, self.burst = rate, float(burst)
        self.tokens = float(burst)
        self.t = time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False

    def wait(self) -> float:
        """Seconds until the next message would be within the budget."""
        return max(0.0, (1.0 - self.tokens) / self.rate)


class OverBudget:
    """A connection that keeps exceeding its rate budget: `refused(now)` is True once its
    refused messages have come without a break of `seconds` for `seconds` (then it is closed).
    A page that bursts briefly (a reconnect, a held key) never gets there."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        self._since: float | None = None
        self._last = 0.0

    def refused(self, now: float) -> bool:
        if self._since is None or now - self._last > self.seconds:
            self._since = now
        self._last = now
        return now - self._since >= self.seconds


class ConnectLimiter:
    """Connection attempts per key (a participant's token): `rate` per second sustained,
    `burst` at once; bounded memory (the oldest keys are forgotten)."""

    def __init__(self, rate: float, burst: int, max_keys: int = 10_000):
        self.rate, self.burst, self.max_keys = rate, burst, max_keys
        self._buckets: dict[str, TokenBucket] = {}

    def allow(self, key: str) -> bool:
        b = self._buckets.pop(key, None) or TokenBucket(self.rate, self.burst)
        self._buckets[key] = b  # most recent last
        while len(self._buckets) > self.max_keys:
            del self._buckets[next(iter(self._buckets))]
        return b.take()
