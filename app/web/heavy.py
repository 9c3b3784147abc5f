"""Heavy work out of the server's process: web exports and replay recordings in a worker pool.

A 300,000-row export built in the server cost every walking participant 44 missed ticks
and left the process 660 MB larger; three at once, 20 % of all ticks. Here each job runs in
a fresh worker process (``spawn``; one job per process, so its memory goes back to the
system when it ends), at a lower CPU priority than the server (nice +10 from the server's) and in its own session,
at most `heavy_workers` at once; the rest wait in order, up to `heavy_queue`, and a request
beyond that gets 503 with Retry-After. A job writes its result to a temporary file, which
the route streams to the client (`FileResponse`, 64 KiB at a time) and deletes afterwards.
`Jobs.state()` is what the export page and ``/admin/api/jobs`` show: running and waiting.
"""

from __future__ import annotations

import asyncio
import itertools
import multiprocessing
import os
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from starlette.background import BackgroundTask
from starlette.responses import FileResponse

from app.settings import Settings

#: The worker's niceness above the server's: its CPU goes to the ticks first.
WORKER_NICE = 10


class Busy(Exception):
    """Every worker busy and the queue full."""


def _lower_priority() -> None:
    # Its own session, hence its own scheduling group where the kernel groups by session
    # (autogroup, on in Debian's kernels): in the server's group, its CPU would come out
    # of the share the server's ticks draw on, whatever its niceness.
    try:
        os.setsid()
    except OSError:
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, min(19, os.getpriority(os.PRIO_PROCESS, 0) + WORKER_NICE))
    except OSError:
        pass


def build_export(settings: Settings, out: str, spreadsheet_safe: bool, pseudonymise: bool) -> int:
    """In the worker: the export zip of the whole database into `out`; its size."""
    from app.store import Store

    store = Store(settings)
    try:
        data = store.export_zip_bytes(spreadsheet_safe=spreadsheet_safe, pseudonymise=pseudonymise)
    finally:
        store.close()
    Path(out).write_bytes(data)
    return len(data)


def build_recording(settings: Settings, out: str, pid: str, trial: int, view: str) -> int:
    """In the worker: one trial's viser recording into `out`; its size."""
    from app.replay.recording import record
    from app.replay.trace import trial_trace
    from app.store import Store

    store = Store(settings)
    try:
        f = store.trial_frames(pid, trial)
        trace = trial_trace(f["samples"], f["trials"], store.meta()["config"], pid, trial)
    finally:
        store.close()
    data = record(trace, view)  # type: ignore[arg-type]
    Path(out).write_bytes(data)
    return len(data)


@dataclass
class Job:
    id: int
    kind: str
    queued_at: float
    started_at: float | None = None


class Jobs:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.workers = settings.heavy_workers
        self.queue_max = settings.heavy_queue
        self._pool: ProcessPoolExecutor | None = None
        self._slots = asyncio.Semaphore(self.workers)
        self._jobs: dict[int, Job] = {}
        self._ids = itertools.count(1)
        self.done = 0
        self.refused = 0

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_lower_priority,
                max_tasks_per_child=1,
            )
        return self._pool

    def state(self) -> dict[str, Any]:
        now = time.monotonic()
        running = [j for j in self._jobs.values() if j.started_at is not None]
        waiting = sorted((j for j in self._jobs.values() if j.started_at is None), key=lambda j: j.id)
        return {"workers": self.workers, "queue_max": self.queue_max, "done": self.done, "refused": self.refused,
                "running": [{"id": j.id, "kind": j.kind, "seconds": round(now - (j.started_at or now), 1)} for j in running],
                "waiting": [{"id": j.id, "kind": j.kind, "position": i + 1, "seconds": round(now - j.queued_at, 1)}
                            for i, j in enumerate(waiting)]}  # fmt: skip

    async def file(self, kind: str, fn: Callable[..., int], *args: Any, media_type: str, filename: str | None = None) -> FileResponse:
        """Run `fn(settings, out, *args)` in a worker when one is free; stream `out`, then delete it."""
        if sum(1 for j in self._jobs.values() if j.started_at is None) >= self.queue_max:
            self.refused += 1
            raise Busy(f"{self.workers} {kind} jobs are running and {self.queue_max} waiting; try again in a minute")
        job = Job(next(self._ids), kind, time.monotonic())
        self._jobs[job.id] = job
        fd, out = tempfile.mkstemp(prefix=f"hai-{kind}-")
        os.close(fd)
        try:
            async with self._slots:
                job.started_at = time.monotonic()
                await asyncio.wrap_future(self._executor().submit(fn, self.settings, out, *args))
        except BaseException:
            os.unlink(out)
            raise
        finally:
            self._jobs.pop(job.id, None)
        self.done += 1
        return FileResponse(out, media_type=media_type, filename=filename, background=BackgroundTask(os.unlink, out))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
