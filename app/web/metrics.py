"""`/metrics`: this server's health in the Prometheus text format, for the lab's monitoring.

Read at each scrape from what the runtime already keeps (nothing is counted twice, and a
scrape touches no database): every tick's lateness as a histogram, missed ticks, the
participants this process serves by where their page is, the sample writer's rows
(written, waiting in memory, refused, fenced), the storage state and this process's
leases. Counters count since the process started (`hai bench server`'s reset also
restarts the tick counters, which Prometheus reads as a restart).

Access: the experimenter's token (`Authorization: Bearer ...`, or a logged-in session),
or, when the server is bound to loopback, a direct request from loopback: a scraper on
the same machine needs no token, while a request that came through a reverse proxy (it
carries X-Forwarded-For or Forwarded) still does. The shipped proxy configurations do
not route /metrics at all (deploy/).
"""

from __future__ import annotations

from collections.abc import Iterator

from fastapi import APIRouter, Request
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily, Metric
from prometheus_client.registry import Collector

from app.flow.steps import SessionStatus
from app.live import Runtime
from app.settings import is_loopback_host
from app.web.security import NotAdmin, _peer, require_admin

router = APIRouter()

STORAGE_STATES = ("ok", "degraded", "unavailable")


class RuntimeCollector(Collector):
    """The metrics of one server process, read from its runtime at each scrape."""

    def __init__(self, runtime: Runtime):
        self.rt = runtime

    def collect(self) -> Iterator[Metric]:
        rt = self.rt
        ring = rt.tick_stats.lateness_ms
        cumulative, buckets = 0, []
        for bound, n in zip((*ring.bounds, float("inf")), ring.bucket_counts):
            cumulative += n
            buckets.append(("+Inf" if bound == float("inf") else repr(bound / 1000.0), cumulative))
        yield HistogramMetricFamily(
            "hai_tick_lateness_seconds",
            "How late each 20 Hz tick started after its deadline.",
            buckets=buckets,
            sum_value=ring.total / 1000.0,
        )
        yield _counter("hai_ticks", "Ticks run (all participants of this process).", rt.tick_stats.ticks)
        yield _counter("hai_missed_ticks", "Whole 50 ms periods the loop missed (gaps in the log's tick).", rt.tick_stats.missed)

        by_status = GaugeMetricFamily("hai_participants", "Participants this process serves, by where their page is.", labels=["state"])
        sessions = list(rt.sessions.values())
        for status in SessionStatus:
            by_status.add_metric([status.value], sum(1 for s in sessions if s.flow.status is status))
        yield by_status

        w = rt.store.writer
        if w is not None:
            yield _counter("hai_rows_written", "Sample rows committed to the database.", w.rows_written)
            yield GaugeMetricFamily("hai_rows_buffered", "Sample rows waiting in memory for the writer.", value=w.pending_rows())
            yield _counter("hai_rows_refused", "Sample rows the writer could not store (docs/RELIABILITY.md).", w.rows_refused)
            yield _counter("hai_rows_fenced", "Rows not written: their participant's lease had moved to another server.", w.rows_fenced)
            yield _counter("hai_writer_commits", "The writer's commits.", w.commits)
            yield _counter("hai_writer_errors", "The writer's failed commits.", w.errors)
            yield GaugeMetricFamily("hai_writer_max_commit_seconds", "The writer's slowest commit so far.", value=w.max_commit_ms / 1000.0)

        storage = GaugeMetricFamily(
            "hai_storage_state", "The storage state: 1 for the current one (degraded: writes wait in memory).", labels=["state"]
        )
        current = rt.store.storage_state()
        for state in STORAGE_STATES:
            storage.add_metric([state], 1.0 if state == current else 0.0)
        yield storage

        leases = rt.leases
        yield GaugeMetricFamily(
            "hai_leases_valid",
            "1 while this process may log for the participants it holds (its leases renewed in time).",
            value=1.0 if leases.valid() else 0.0,
        )
        yield _counter("hai_lease_handovers", "Participants this process let go to another server or tab.", leases.handovers)
        yield _counter("hai_lease_takeovers", "Participants this process took over from another server.", leases.takeovers)


def _counter(name: str, doc: str, value: float) -> CounterMetricFamily:
    return CounterMetricFamily(name, doc, value=value)


def registry_for(runtime: Runtime) -> CollectorRegistry:
    # One registry per app, not the process-wide default: tests run several apps in one process.
    registry = CollectorRegistry(auto_describe=False)
    registry.register(RuntimeCollector(runtime))
    return registry


def _direct_from_loopback(request: Request) -> bool:
    settings = request.app.state.settings
    forwarded = "x-forwarded-for" in request.headers or "forwarded" in request.headers
    return is_loopback_host(settings.host) and is_loopback_host(_peer(request)) and not forwarded


@router.get("/metrics", include_in_schema=False)
async def metrics(request: Request) -> Response:
    if not _direct_from_loopback(request):
        try:
            await require_admin(request)
        except NotAdmin:
            # A scraper is no browser: a 401 it can report, never the log-in page.
            return Response(
                "the experimenter's token is needed (Authorization: Bearer ...)\n",
                status_code=401,
                media_type="text/plain",
                headers={"WWW-Authenticate": "Bearer"},
            )
    body = generate_latest(request.app.state.metrics_registry)
    return Response(body, media_type=CONTENT_TYPE_LATEST)
