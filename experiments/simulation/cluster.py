"""Run independent jobs on Dask: local single-threaded worker processes, or a running scheduler."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any


def run_all(fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]], *, workers: int = 1, scheduler: str | None = None,
            progress: bool = False, desc: str = "jobs") -> Iterator[Any]:  # fmt: skip
    """Yield ``fn(*job)`` for every job as each finishes (a job's error is re-raised here, with its traceback)."""
    import dask
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        # One single-threaded process per worker: the simulation is pure Python (GIL-bound).
        with dask.config.set({"distributed.worker.daemon": False}):
            cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=":0")
        client = Client(cluster)
    try:
        futures = [client.submit(fn, *job, pure=False) for job in jobs]
        with tqdm(total=len(futures), desc=desc, disable=not progress) as bar:
            for fut in as_completed(futures):
                yield fut.result()
                bar.update(1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
