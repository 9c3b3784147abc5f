"""Keeping time on the event loop: a precise timer, tick slots, and a rate limiter."""

from __future__ import annotations

import asyncio
import heapq
import math
import threading
import time
from collections.abc import Iterable

from model.params import DT

SLOTS = 50  # 1 ms slots of the 50 ms period: 5 ms slots (10) saved 14 % CPU at 100 participants but made tick lateness p99 14 ms


class PreciseTimer:
    """Wakes coroutines at monotonic deadlines with sub-millisecond precision.

    asyncio's own timers wait in epoll, whose timeout is whole milliseconds rounded up:
    every tick would start 0-1 ms late by construction. One thread sleeps until the
    earliest deadline (the OS sleeps to the microsecond) and hands the wake-up to the
    loop, which its self-pipe delivers at once.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, asyncio.AbstractEventLoop, asyncio.Future[None]]] = []
        self._cond = threading.Condition()
        self._seq = 0
        self._thread = threading.Thread(target=self._run, name="hai-timer", daemon=True)
        self._thread.start()

    async def sleep_until(self, deadline: float) -> None:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        with self._cond:
            self._seq += 1
            heapq.heappush(self._heap, (deadline, self._seq, loop, fut))
            if self._heap[0][1] == self._seq:
                self._cond.notify()
        await fut

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._heap or self._heap[0][0] > time.monotonic():
                    self._cond.wait(self._heap[0][0] - time.monotonic() if self._heap else None)
                now = time.monotonic()
                due: dict[asyncio.AbstractEventLoop, list[asyncio.Future[None]]] = {}
                while self._heap and self._heap[0][0] <= now:
                    _, _, loop, fut = heapq.heappop(self._heap)
                    due.setdefault(loop, []).append(fut)
            # Outside the lock, and one hand-over per loop for every deadline that is due:
            # a coroutine adding its next deadline must not wait for this thread to get
            # the GIL back, and each hand-over costs the loop a self-pipe wake-up.
            for loop, futs in due.items():
                try:
                    loop.call_soon_threadsafe(_wake, futs)
                except RuntimeError:  # the loop has closed
                    pass


def _wake(futs: list[asyncio.Future[None]]) -> None:
    for fut in futs:
        if not fut.done():
            fut.set_result(None)


TIMER = PreciseTimer()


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
