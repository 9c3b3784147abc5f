"""The drift-free 20 Hz loop of one running phase (deadline = start + k * 50 ms).

A tick's lateness is its actual start minus its deadline; a period the loop misses
entirely is skipped, not caught up, and leaves a gap in ``tick``. The participant's page
draws its own view every display frame; each tick streams the robot to it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass, field

from app.live.clock import sleep_until
from app.live.rings import TICK_LATE_BOUNDS_MS, CountingRing
from app.live.session import LiveSession
from model.params import DT

log = logging.getLogger(__name__)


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


async def run_ticker(s: LiveSession, t0: float, stats: TickStats) -> None:
    k = 0
    try:
        while True:
            deadline = t0 + k * DT
            if deadline > time.monotonic():
                await sleep_until(deadline)
            now = time.monotonic()
            if not s.lease_valid():
                log.error("participant %s: this server's lease is stale; pausing, the pause row held back", s.pid)
                s.fence(deadline)
                return
            late = now - deadline
            if late >= DT:
                # Whole periods missed: not caught up, they leave a gap in `tick`.
                n = int(late // DT)
                k += n
                deadline += n * DT
                late = now - deadline
                s.flow.skip_periods(n)
                s.missed_ticks += n
                stats.missed += n
            s.lateness_ms.append(late * 1000.0)
            stats.lateness_ms.append(late * 1000.0)
            stats.ticks += 1
            ended = s.tick(deadline)
            k += 1
            if ended:
                return
    except asyncio.CancelledError:
        raise
    except Exception:
        log.exception("participant %s: tick loop failed; pausing", s.pid)
        s.halt()
