"""`hai simulate sweep`: per_seed.csv and summary.json in the issue's shape; resumes."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from experiments.simulation.sweep import PER_SEED_COLUMNS, SweepConfig, run_sweep

pytestmark = pytest.mark.slow

TINY = SweepConfig(counts=(2, 2, 2, 2), participants=4, chains=2, iterations=300, warmup=150)


def test_a_sweep_writes_its_tables_and_resumes(tmp_path: Path) -> None:
    # One seed, then resumed to two, on one running Dask scheduler (`--scheduler`) with one
    # worker: the worker compiles PyMC's model for the first seed and keeps it for the second.
    from dask.distributed import LocalCluster

    out = tmp_path / "sw"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        run_sweep(out, 1, TINY, scheduler=cluster.scheduler_address, progress=False)
        assert sorted(pd.read_csv(out / "per_seed.csv")["seed"].unique()) == [1]
        before = (out / "seeds" / "seed-0001.json").stat().st_mtime_ns
        summary = run_sweep(out, 2, TINY, scheduler=cluster.scheduler_address, progress=False)
    info = json.loads((out / "sweep.json").read_text())
    assert info["scheduler"] == cluster.scheduler_address
    assert info["ran_now"] == [2]  # the finished seed is kept, only the new one runs
    assert (out / "seeds" / "seed-0001.json").stat().st_mtime_ns == before
    per = pd.read_csv(out / "per_seed.csv")
    assert list(per.columns) == list(PER_SEED_COLUMNS)
    assert len(per) == 2 * 4 and sorted(per["seed"].unique()) == [1, 2]
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == summary
    assert set(summary) == {"seeds", "share", "p_mu1_positive"} and summary["seeds"] == 2
    assert set(summary["share"]) == {"h1_highest", "h1_tukey_all", "h3_rw_largest_movement"}
    assert all(v in (0.0, 0.5, 1.0) for v in summary["share"].values())  # shares of two seeds
    assert {k: len(v) for k, v in summary["p_mu1_positive"].items()} == {c: 2 for c in TINY.conditions}
    with pytest.raises(ValueError, match="other settings"):
        run_sweep(out, 1, SweepConfig(counts=(1, 1, 1, 1)), progress=False)
