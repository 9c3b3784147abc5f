"""app/bench/machine.py: the hypervisor's steal, second by second, against the server's ticks over the budget."""

from __future__ import annotations

import pytest
from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import HistogramMetricFamily

from app.bench.load import TARGETS
from app.bench.machine import LATENESS, CpuTimes, Lateness, Sample, cpu_times, lateness, split_by_steal
from app.live.rings import TICK_LATE_BOUNDS_MS


def _metrics(buckets: list[tuple[str, int]]) -> str:
    class One:
        def collect(self):  # type: ignore[no-untyped-def]
            yield HistogramMetricFamily(LATENESS, "lateness", buckets=buckets, sum_value=1.0)

    registry = CollectorRegistry(auto_describe=False)
    registry.register(One())  # type: ignore[arg-type]
    return generate_latest(registry).decode()


def test_the_bench_budget_is_a_bucket_of_the_servers_lateness_histogram() -> None:
    assert TARGETS["tick_late_ms_p99"] in TICK_LATE_BOUNDS_MS


def test_lateness_reads_all_ticks_and_those_within_the_budget_from_metrics() -> None:
    text = _metrics([("0.001", 3), ("0.005", 8), ("0.01", 9), ("+Inf", 10)])
    assert lateness(text, 0.005) == Lateness(ticks=10, within=8)
    with pytest.raises(ValueError, match="no hai_tick_lateness_seconds bucket at 0.004"):
        lateness(text, 0.004)
    with pytest.raises(ValueError, match="no hai_tick_lateness_seconds"):
        lateness("# nothing\n", 0.005)


def test_ticks_over_the_budget_are_split_by_whether_the_hypervisor_took_cpu_in_their_second() -> None:
    def at(steal: int, total: int, ticks: int, within: int) -> Sample:
        return Sample(CpuTimes(steal, total), Lateness(ticks, within))

    samples = [
        at(100, 10_000, 50_000, 49_000),
        at(100, 10_200, 52_000, 50_996),  # no steal: 2000 ticks, 4 over
        at(110, 10_400, 54_000, 52_896),  # 10 jiffies stolen: 2000 ticks, 100 over
        at(110, 10_600, 56_000, 54_896),  # no steal: 2000 ticks, none over
    ]
    got = split_by_steal(samples)
    assert got == {
        "machine_steal_pct": round(100 * 10 / 600, 2),
        "seconds_without_steal": 2,
        "seconds_with_steal": 1,
        "late_over_budget_pct": round(100 * 104 / 6000, 3),
        "late_over_budget_pct_without_steal": 0.1,
        "late_over_budget_pct_with_steal": 5.0,
    }
    assert split_by_steal(samples[:1])["late_over_budget_pct"] is None  # no interval: nothing measured


def test_cpu_times_reads_this_machine() -> None:
    a = cpu_times()
    assert a is not None and 0 <= a.steal <= a.total  # Linux: CI runs here
