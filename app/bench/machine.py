"""What the machine did while a benchmark ran: the server process's memory, CPU and waits for
a CPU, and, second by second, the CPU time the hypervisor took (steal).

On a virtual machine the host runs other guests on the same physical CPUs. The guest's
kernel counts the time a CPU was taken from it as *steal* (/proc/stat); during it every
process, the server's loop among them, simply does not run, so ticks start late whatever
the server does. `hai bench load` therefore samples the machine's counters and the server's
tick-lateness histogram (its `/metrics`, as a lab's monitoring reads it) once a second and
splits the ticks over the budget between the seconds in which the hypervisor took nothing
and those in which it took some. The target is judged on every tick all the same; the split
says how much of a miss was the machine's.
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prometheus_client.parser import text_string_to_metric_families

#: The histogram of /metrics (app/web/metrics.py) whose buckets the split reads.
LATENESS = "hai_tick_lateness_seconds"


def rss_mb(pid: int) -> float:
    """Resident set size of a process (VmRSS in /proc/PID/status), MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for process {pid}")


def runqueue_wait_s(pid: int) -> float:
    """Seconds the process's main thread (the loop) was ready to run but waited for a CPU
    (/proc/PID/schedstat): on a shared machine, what the others took from its ticks."""
    return int(Path(f"/proc/{pid}/task/{pid}/schedstat").read_text().split()[1]) / 1e9


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process and its threads so far (/proc/PID/stat), seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class CpuTimes:
    """The machine's CPU counters (all CPUs, in USER_HZ jiffies) at one moment."""

    steal: int
    total: int


def cpu_times() -> CpuTimes | None:
    """Now, from /proc/stat's first line; None where there is none (not Linux)."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    steal = fields[7] if len(fields) > 7 else 0
    return CpuTimes(steal=steal, total=sum(fields[:8]))


@dataclass(frozen=True)
class Lateness:
    """The server's tick counts so far: all ticks, and those within `budget_s`."""

    ticks: int
    within: int


def lateness(metrics_text: str, budget_s: float) -> Lateness:
    """The tick counts from a /metrics page; `budget_s` must be one of the histogram's bounds."""
    for family in text_string_to_metric_families(metrics_text):
        if family.name != LATENESS:
            continue
        within = count = None
        for s in family.samples:
            if s.name == LATENESS + "_bucket" and float(s.labels["le"]) == budget_s:
                within = int(s.value)
            elif s.name == LATENESS + "_count":
                count = int(s.value)
        if within is None or count is None:
            raise ValueError(f"/metrics has no {LATENESS} bucket at {budget_s} s")
        return Lateness(ticks=count, within=within)
    raise ValueError(f"/metrics has no {LATENESS}")


@dataclass(frozen=True)
class Sample:
    """The machine's counters and the server's tick counts, read together."""

    cpu: CpuTimes
    late: Lateness


def split_by_steal(samples: Sequence[Sample]) -> dict[str, Any]:
    """Ticks over the budget in the intervals between consecutive samples, split by whether
    the hypervisor took any CPU time in the interval; percentages of the ticks in each part
    (None for a part with no ticks)."""
    parts = {"free": [0, 0, 0], "stolen": [0, 0, 0]}  # intervals, ticks, ticks over the budget
    steal = total = 0
    for a, b in zip(samples, samples[1:]):
        stolen = b.cpu.steal - a.cpu.steal
        steal += stolen
        total += b.cpu.total - a.cpu.total
        part = parts["stolen" if stolen > 0 else "free"]
        ticks = b.late.ticks - a.late.ticks
        part[0] += 1
        part[1] += ticks
        part[2] += ticks - (b.late.within - a.late.within)

    def pct(over: int, ticks: int) -> float | None:
        return round(100.0 * over / ticks, 3) if ticks else None

    free, stolen_part = parts["free"], parts["stolen"]
    return {
        "machine_steal_pct": round(100.0 * steal / total, 2) if total else None,
        "seconds_without_steal": free[0],
        "seconds_with_steal": stolen_part[0],
        "late_over_budget_pct": pct(free[2] + stolen_part[2], free[1] + stolen_part[1]),
        "late_over_budget_pct_without_steal": pct(free[2], free[1]),
        "late_over_budget_pct_with_steal": pct(stolen_part[2], stolen_part[1]),
    }


async def sample_each_second(http: Any, base: str, until: float, budget_s: float) -> list[Sample]:
    """On every whole second from now until `until` (and at `until`): the machine's CPU
    counters and the server's tick counts (its /metrics, which a loopback request may read
    without a token). The times are fixed in advance, so a slow answer does not stretch the
    seconds that follow it."""
    samples: list[Sample] = []
    start, k = time.monotonic(), 0
    while True:
        cpu = cpu_times()
        r = await http.get(f"{base}/metrics")
        r.raise_for_status()
        if cpu is None:
            return []
        samples.append(Sample(cpu, lateness(r.text, budget_s)))
        now = time.monotonic()
        if now >= until:
            return samples
        k += 1
        await asyncio.sleep(max(0.0, min(start + k, until) - now))
