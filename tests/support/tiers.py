"""`make test`: the fast tier, then the rest of the suite, each test once, with both wall times.

    python tests/support/tiers.py            # both tiers; prints their times and one count line
    python tests/support/tiers.py fast       # the fast tier alone (`make test-fast`)
    python tests/support/tiers.py -- ARGS    # plain pytest with ARGS (`make test ARGS=...`)

The fast tier (tests marked ``fast`` by tests/conftest.py) is pure CPU: it runs on every
core (pytest-xdist; `FAST_WORKERS`, default auto). The rest waits on servers, browsers and
PostgreSQL in real time, so more workers than cores help: `REST_WORKERS`, default 3 on an
idle machine and fewer on a busy one (`rest_workers`; 1 runs it serially). tests/conftest.py
keeps a file's tests on one worker and the browser tests in two lanes, and starts the longest
groups first. The last line is the whole suite's count,
"suite: N passed, N failed", which CI reads.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
#: Targets of issue 25 on the 2-core test machine, in seconds.
FAST_TARGET_S, WHOLE_TARGET_S = 180, 600
FAST_WORKERS = os.environ.get("FAST_WORKERS", "auto")
REST_WORKERS = os.environ.get("REST_WORKERS", "")
#: The suite's environment: with bytecode caching, whatever PYTHONDONTWRITEBYTECODE says. It
#: starts Python by the hundred (xdist workers, servers, `hai` commands), and without the
#: cache each compiled our modules from source, and each worker rewrote the tests' asserts
#: anew: collecting the rest took 12.5 CPU-s a process, 8.4 s cached (__pycache__ is ignored by git).
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def rest_workers(other_cores: float) -> str:
    """The rest tier's workers, given how many cores other work kept busy during the fast tier:
    3 on an otherwise idle machine, 2 when others used a core, 1 when they used two. Two
    suites side by side with 3 workers each reached a load of 32 on two cores, and real-time
    waits (a server's start, a page's click) ran out."""
    return "3" if other_cores < 1 else "2" if other_cores < 2 else "1"


def _busy_seconds() -> float | None:
    """CPU seconds the whole machine has spent busy (Linux /proc/stat), or None elsewhere."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    busy = sum(fields[:3]) + sum(fields[5:8])  # user nice system, irq softirq steal (not idle, iowait)
    return busy / os.sysconf("SC_CLK_TCK")


def _children_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


@dataclass
class Run:
    name: str
    seconds: float
    returncode: int
    tests: int = 0
    failed: int = 0
    skipped: int = 0


def _pytest(name: str, args: list[str], junit: Path) -> Run:
    cmd = [sys.executable, "-m", "pytest", *args, f"--junitxml={junit}"]
    print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
    t0 = time.monotonic()
    rc = subprocess.call(cmd, cwd=REPO, env=ENV)
    run = Run(name, time.monotonic() - t0, rc)
    if junit.is_file():
        for suite in ET.parse(junit).getroot().iter("testsuite"):
            run.tests += int(suite.get("tests", 0))
            run.failed += int(suite.get("failures", 0)) + int(suite.get("errors", 0))
            run.skipped += int(suite.get("skipped", 0))
    return run


def _workers(n: str) -> list[str]:
    # loadgroup: the groups tests/conftest.py gives (a file; a browser lane) stay on one worker.
    return [] if n in ("0", "1") else ["-n", n, "--dist", "loadgroup"]


def _line(what: str, runs: list[Run], target: float) -> str:
    s = sum(r.seconds for r in runs)
    ok = "within" if s <= target else "OVER"
    return f"{what}: {sum(r.tests for r in runs)} tests in {s:.0f} s ({s / 60:.1f} min; {ok} the target of {target / 60:.0f} min)"


def main(argv: list[str]) -> int:
    if argv[:1] == ["--"]:
        return subprocess.call([sys.executable, "-m", "pytest", *argv[1:]], cwd=REPO, env=ENV)
    with tempfile.TemporaryDirectory(prefix="hai-tiers-") as tmp:
        # TIERS_JUNIT_DIR keeps the JUnit XML of both runs (every test's time) for a look afterwards.
        out = Path(os.environ.get("TIERS_JUNIT_DIR") or tmp)
        out.mkdir(parents=True, exist_ok=True)
        busy0, ours0 = _busy_seconds(), _children_seconds()
        runs = [_pytest("fast tier", ["-m", "fast", *_workers(FAST_WORKERS)], out / "fast.xml")]
        busy1, ours1 = _busy_seconds(), _children_seconds()
        if argv[:1] != ["fast"]:
            other = 0.0 if busy0 is None or busy1 is None else max(0.0, (busy1 - busy0) - (ours1 - ours0)) / runs[0].seconds
            n = REST_WORKERS or rest_workers(other)
            print(f"the rest: {n} workers (other work used {other:.1f} of {os.cpu_count()} cores during the fast tier)", flush=True)
            runs.append(_pytest("the rest", ["-m", "not fast", *_workers(n)], out / "rest.xml"))
    print(_line("fast tier", runs[:1], FAST_TARGET_S))
    if len(runs) > 1:
        print(_line("whole suite", runs, WHOLE_TARGET_S))
    failed = sum(r.failed for r in runs)
    passed = sum(r.tests - r.failed - r.skipped for r in runs)
    print(f"suite: {passed} passed, {failed} failed, {sum(r.skipped for r in runs)} skipped")
    bad = [r.returncode for r in runs if r.returncode != 0]
    return bad[0] if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
