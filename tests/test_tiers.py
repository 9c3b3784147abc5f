"""`make test` (tests/support/tiers.py) gives the rest tier fewer workers when other work keeps the cores busy."""

from __future__ import annotations

import subprocess
import sys
import time

import tiers

SPIN = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end: pass"


def _other_cores(start_other: bool) -> float:
    other = subprocess.Popen([sys.executable, "-c", SPIN.format(s=3)]) if start_other else None
    busy0, ours0, t0 = tiers._busy_seconds(), tiers._children_seconds(), time.monotonic()
    subprocess.call([sys.executable, "-c", SPIN.format(s=1)])  # our own work: a child we wait for
    busy1, ours1, wall = tiers._busy_seconds(), tiers._children_seconds(), time.monotonic() - t0
    if other is not None:
        other.kill()
        other.wait()
    assert busy0 is not None and busy1 is not None
    return ((busy1 - busy0) - (ours1 - ours0)) / wall


def test_our_own_work_is_not_counted_as_other_work() -> None:
    assert _other_cores(start_other=False) < 0.5


def test_a_process_that_is_not_ours_counts_as_other_work_and_takes_a_worker_away() -> None:
    other = _other_cores(start_other=True)
    assert other > 0.6
    assert tiers.rest_workers(0.1) == "3" and tiers.rest_workers(other) in ("2", "1") and tiers.rest_workers(2.5) == "1"
