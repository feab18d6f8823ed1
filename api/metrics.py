"""What ``GET /metrics`` exposes, with ``prometheus_client``: this API process's own
figures (process CPU, memory and open files, Python GC, per-route request latency
histograms, frames accepted) and the service's, read from the database at most every
few seconds (frames and jobs by state, workers alive, frame latency and job run time
histograms, bytes per collection), so that scrapers cannot slow ingest."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING

from prometheus_client import (
    CollectorRegistry,
    GCCollector,
    Histogram,
    PlatformCollector,
    ProcessCollector,
)
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector

from service.store.frames import SKIPPED_COUNTER

if TYPE_CHECKING:
    from api.deps import AppContext

#: A worker whose heartbeat is older than this is not counted as alive.
WORKER_ALIVE_S = 60.0
#: the database's counts and histograms are read at most this often
DATABASE_CACHE_S = 5.0
#: bytes per collection change slowly and cost a command each: read once a minute
USAGE_CACHE_S = 60.0
#: request latency buckets (seconds): a POST of a frame takes tens of milliseconds, a
#: world-model query up to seconds
REQUEST_BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, math.inf)


class RequestMetrics:
    """One API process's registry: process and GC collectors, the request histogram, and
    (once ``bind`` gave it the context) the figures read from the database."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        ProcessCollector(registry=self.registry)
        PlatformCollector(registry=self.registry)
        GCCollector(registry=self.registry)
        self.requests = Histogram(
            "objectworld_http_request_duration_seconds",
            "Seconds spent serving HTTP requests, by method, route template and status.",
            ("method", "route", "status"),
            buckets=REQUEST_BUCKETS_S,
            registry=self.registry,
        )
        self._bound = False

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        self.requests.labels(method, route, str(status)).observe(seconds)

    def bind(self, ctx: AppContext) -> None:
        """Register the collectors that read ``ctx`` (once; the context is built after the
        middleware that owns this registry)."""
        if not self._bound:
            self.registry.register(ServiceCollector(ctx))
            self._bound = True


class _Cached:
    """``read()``'s metric families, read again only after ``ttl_s``."""

    def __init__(self, ttl_s: float, read: Callable[[], list[Metric]]) -> None:
        self.ttl_s, self.read = ttl_s, read
        self._at: float | None = None
        self._families: list[Metric] = []

    def __call__(self) -> list[Metric]:
        now = time.monotonic()
        if self._at is None or now - self._at >= self.ttl_s:
            self._families, self._at = self.read(), now
        return self._families


class ServiceCollector(Collector):
    """The service's figures: this process's accepted frames (live), the database's counts
    and histograms (cached DATABASE_CACHE_S) and bytes per collection (USAGE_CACHE_S)."""

    def __init__(self, ctx: AppContext) -> None:
        self.ctx = ctx
        self.database = _Cached(DATABASE_CACHE_S, self._database)
        self.usage = _Cached(USAGE_CACHE_S, self._usage)

    def collect(self) -> Iterator[Metric]:
        yield CounterMetricFamily(
            "objectworld_frames_received",
            "Frames accepted by this API process.",
            value=self.ctx.ingest.accepted_total,
        )
        yield from self.database()
        yield from self.usage()

    def describe(self) -> Iterable[Metric]:
        return []  # nothing read at registration: the database may not answer yet

    def _database(self) -> list[Metric]:
        ctx = self.ctx
        frames = GaugeMetricFamily(
            "objectworld_frames", "Frames stored, by processing state.", labels=["state"]
        )
        skipped = ctx.store.counters.current(SKIPPED_COUNTER)
        for state, n in sorted(ctx.store.frames.count_by_state(skipped=skipped).items()):
            frames.add_metric([state], n)
        jobs = GaugeMetricFamily("objectworld_jobs", "Jobs by state.", labels=["state"])
        for state, n in sorted(ctx.jobs.count_by_state().items()):
            jobs.add_metric([state], n)
        alive = GaugeMetricFamily(
            "objectworld_workers_alive",
            "Workers that heart-beat recently.",
            value=len(ctx.jobs.live_workers(WORKER_ALIVE_S)),
        )
        return [
            frames,
            jobs,
            alive,
            self._histogram(
                "frame_latency",
                "objectworld_frame_latency_seconds",
                "Seconds from a frame's receipt to the end of its processing.",
            ),
            self._histogram(
                "job_run", "objectworld_job_run_seconds", "Seconds a worker spent running one job."
            ),
        ]

    def _histogram(self, stat: str, name: str, text: str) -> Metric:
        rows, _count, total = self.ctx.store.stats.histogram(stat)
        buckets = [("+Inf" if math.isinf(le) else f"{le:g}", n) for le, n in rows]
        return HistogramMetricFamily(name, text, buckets=buckets, sum_value=total)

    def _usage(self) -> list[Metric]:
        family = GaugeMetricFamily(
            "objectworld_collection_bytes",
            "Data bytes per collection (GridFS: fs.*).",
            labels=["collection"],
        )
        for name, u in self.ctx.store.usage().items():
            family.add_metric([name], u["bytes"])
        return [family]
