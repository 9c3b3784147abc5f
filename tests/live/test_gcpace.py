"""The loop, not CPython's allocation count, decides when the garbage collector runs."""

from __future__ import annotations

import asyncio
import gc
import threading
from concurrent.futures import ThreadPoolExecutor

from app.live.gcpace import SAFETY_THRESHOLD, GcPacer


def _churn(keep: list[list[int]]) -> None:
    # What the server does each tick: new objects that live a while, old ones freed at once.
    # Allocations and frees nearly cancel, so CPython's own trigger would wait and wait.
    keep.append([0])
    if len(keep) > 3000:
        del keep[:1500]


def test_while_the_pacer_runs_every_collection_is_one_of_its_passes_at_its_cadence() -> None:
    seen: list[int] = []
    loop_thread: list[int] = []

    def watch(phase: str, info: dict[str, int]) -> None:
        # Only this loop's collections: another thread of this worker may collect meanwhile.
        if phase == "start" and threading.get_ident() in loop_thread:
            seen.append(info["generation"])

    before = gc.get_threshold()
    pacer = GcPacer(young_s=0.01, middle_every=4, full_s=0.25)

    async def main() -> None:
        loop_thread.append(threading.get_ident())
        pacer.start(asyncio.get_running_loop())
        assert gc.get_threshold()[0] == SAFETY_THRESHOLD
        gc.callbacks.append(watch)
        try:
            keep: list[list[int]] = []
            t_end = asyncio.get_running_loop().time() + 0.6
            while asyncio.get_running_loop().time() < t_end:
                for _ in range(300):
                    _churn(keep)
                await asyncio.sleep(0.002)
        finally:
            gc.callbacks.remove(watch)
            pacer.stop()

    # A loop of its own in a thread of its own: this worker's main thread may have a loop
    # running already (Playwright's sync API, from a browser test before this one).
    try:
        with ThreadPoolExecutor(1) as pool:
            pool.submit(asyncio.run, main()).result(timeout=30)
        assert gc.get_threshold() == before  # given back as it was
        assert gc.get_freeze_count() > 0  # what was imported before serving is out of view
        assert sorted(seen) == sorted([0] * pacer.passes[0] + [1] * pacer.passes[1] + [2] * pacer.passes[2])
        assert pacer.passes[0] >= 20 and pacer.passes[1] >= 5 and pacer.passes[2] >= 1
    finally:
        gc.unfreeze()  # this test's process is not a server's: give its objects back to the collector
