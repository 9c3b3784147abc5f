"""The garbage collector at the loop's pace, so that its pauses stay shorter than a tick's slack.

CPython starts a young-generation pass when allocations minus deallocations pass 700. On
this server the two nearly cancel: every tick makes a row and its poses, and the writer
frees a committed batch of older rows at once. So a pass sometimes waits 1 to 3 s, finds
~15,000 young objects and stalls the loop 5-10 ms (measured at 100 participants with
views, `hai bench load --participants 100 --views`), which every tick due meanwhile waits
out. A full pass over what serving made stalled it 40 ms.

Here the loop runs the passes itself at a fixed cadence: the young generation every
`young_s` (a fraction of a millisecond: it holds only what the last few ticks made), the
middle one every `middle_every` young passes, and a full pass every `full_s`. CPython's
own trigger stays armed, far higher, for when the loop is not running the pacer (a
blocked loop, a burst of allocations). Everything imported before serving is frozen out
of the collector's view first: a full pass over numpy, pandas and viser took ~100 ms.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import time
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

#: CPython's trigger while the pacer runs: net allocations since the last pass. The pacer
#: passes every `young_s`, long before a steady server gets near this.
SAFETY_THRESHOLD = 50_000


@dataclass
class GcPacer:
    young_s: float = 0.05
    middle_every: int = 20
    full_s: float = 120.0
    # By generation, for the runtime's stats: how many passes, and the longest (ms).
    passes: list[int] = field(default_factory=lambda: [0, 0, 0])
    slowest_ms: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _saved: tuple[int, int, int] | None = None
    _task: asyncio.Task[None] | None = None

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        gc.collect()
        gc.freeze()
        if self.young_s <= 0:
            return  # CPython's own trigger (`gc_pace_s = 0`): for comparing the two
        self._saved = gc.get_threshold()
        gc.set_threshold(SAFETY_THRESHOLD, self._saved[1], self._saved[2])
        self._task = loop.create_task(self._run(), name="gc-pacer")

    def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            self._task = None
        if self._saved is not None:
            gc.set_threshold(*self._saved)  # an in-process server (the tests) gives the process back as it was
            self._saved = None

    def collect(self, generation: int) -> None:
        t0 = time.perf_counter()
        gc.collect(generation)
        self.passes[generation] += 1
        self.slowest_ms[generation] = max(self.slowest_ms[generation], (time.perf_counter() - t0) * 1000.0)

    async def _run(self) -> None:
        young = 0
        full_due = time.monotonic() + self.full_s
        while True:
            await asyncio.sleep(self.young_s)
            try:
                young += 1
                if time.monotonic() >= full_due:
                    self.collect(2)
                    full_due = time.monotonic() + self.full_s
                elif young % self.middle_every == 0:
                    self.collect(1)
                else:
                    self.collect(0)
            except Exception:  # a finalizer's error must not end the pacing
                log.exception("garbage collection pass")
