"""`make test` (tests/support/tiers.py) gives the rest tier fewer workers when other work keeps the cores busy."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import tiers

# Burns `cpu` seconds of CPU (not of wall time: on a busy machine that takes longer), then
# writes `done` if given.
BURN = """import sys, time
end = time.process_time() + float(sys.argv[1])
while time.process_time() < end: pass
if len(sys.argv) > 2: open(sys.argv[2], "w").close()
"""


def test_a_child_we_wait_for_is_counted_as_ours() -> None:
    ours0 = tiers._children_seconds()
    subprocess.call([sys.executable, "-c", BURN, "0.5"])
    assert tiers._children_seconds() - ours0 >= 0.45


def test_a_process_that_is_not_ours_counts_as_other_work(tmp_path: Path) -> None:
    # A process not ours (orphaned: its parent, a shell, exits at once) burns 0.5 s of CPU.
    # Whatever else the machine does, the busy time beyond ours then holds at least that.
    done = tmp_path / "done"
    busy0, ours0 = tiers._busy_seconds(), tiers._children_seconds()
    subprocess.call(["sh", "-c", f'"{sys.executable}" -c \'{BURN}\' 0.5 "{done}" &'])
    deadline = time.monotonic() + 120
    while not done.exists():
        assert time.monotonic() < deadline
        time.sleep(0.05)
    busy1, ours1 = tiers._busy_seconds(), tiers._children_seconds()
    assert busy0 is not None and busy1 is not None
    assert (busy1 - busy0) - (ours1 - ours0) >= 0.45


def test_the_rest_tier_gets_a_worker_fewer_for_each_core_others_use() -> None:
    assert [tiers.rest_workers(c) for c in (0.0, 0.9, 1.0, 1.9, 2.0, 3.5)] == ["3", "3", "2", "2", "1", "1"]
