"""Prometheus metrics of one app (its own registry: two apps in one process never mix).

::

    kaihara_kf_requests_total{endpoint, status}     answers, by route template and status
    kaihara_kf_request_seconds{endpoint}            whole request, histogram
    kaihara_kf_render_seconds{op}                   one job inside its worker, histogram
    kaihara_kf_rejected_uploads_total{reason}       uploads answered 4xx/5xx, by error code
    kaihara_kf_pool_size                            worker processes configured
    kaihara_kf_workers_alive / _busy                worker processes running / on a job
    kaihara_kf_queue_length                         requests waiting for a worker
    kaihara_kf_worker_restarts_total                workers replaced (crash, timeout)
    kaihara_kf_jobs_total                           jobs a worker finished
    kaihara_kf_connections_closed_total{reason}     closed by the server: cap | head_timeout
    kaihara_kf_token_requests_total{token, status}  answers by token name ("-": none), with tokens on
    kaihara_kf_refused_total{reason, token}         unauthorized | cross_site | rate_limited | too_many_jobs

Pool figures are read from the pool at scrape time, so they cannot drift.
"""

from __future__ import annotations

__all__ = ["Metrics"]

_LATENCY_BUCKETS = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0)


class Metrics:
    def __init__(self, pool):
        from prometheus_client import CollectorRegistry, Counter, Histogram

        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter("kaihara_kf_requests", "HTTP answers by endpoint and status",
                                ("endpoint", "status"), registry=self.registry)
        self.latency = Histogram("kaihara_kf_request_seconds", "Whole request time by endpoint", ("endpoint",),
                                 buckets=_LATENCY_BUCKETS, registry=self.registry)
        self.render = Histogram("kaihara_kf_render_seconds", "Time of one job inside its worker", ("op",),
                                buckets=_LATENCY_BUCKETS, registry=self.registry)
        self.rejected = Counter("kaihara_kf_rejected_uploads", "Uploads refused, by error code", ("reason",),
                                registry=self.registry)
        # Labelled by token *name*: bounded by the tokens file, and never a secret.
        self.by_token = Counter("kaihara_kf_token_requests", "HTTP answers by token name and status",
                                ("token", "status"), registry=self.registry)
        self.refusals = Counter("kaihara_kf_refused", "Requests refused by the access layer, by reason and token",
                                ("reason", "token"), registry=self.registry)
        self.tokens_on = False  # set by create_app when the server has tokens
        #: reason -> count, filled by the connection guards (set by :func:`.server.serve`)
        self.connections_closed: dict = {}
        self.registry.register(_PoolCollector(pool, self))

    def observe_request(self, endpoint: str, status: int, seconds: float, token: str | None = None) -> None:
        self.requests.labels(endpoint, str(status)).inc()
        self.latency.labels(endpoint).observe(seconds)
        if self.tokens_on:
            self.by_token.labels(token or "-", str(status)).inc()

    def refused(self, reason: str, token: str) -> None:
        self.refusals.labels(reason, token).inc()

    def render_time(self, op: str, seconds: float) -> None:
        self.render.labels(op).observe(seconds)

    def reject(self, reason: str) -> None:
        self.rejected.labels(reason).inc()

    def exposition(self) -> tuple[bytes, str]:
        from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

        return generate_latest(self.registry), CONTENT_TYPE_LATEST


class _PoolCollector:
    def __init__(self, pool, metrics):
        self.pool, self.metrics = pool, metrics

    def describe(self):
        return []

    def collect(self):
        from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

        p = self.pool
        yield GaugeMetricFamily("kaihara_kf_pool_size", "Worker processes configured", value=p.size)
        yield GaugeMetricFamily("kaihara_kf_workers_alive", "Worker processes running", value=p.alive())
        yield GaugeMetricFamily("kaihara_kf_workers_busy", "Worker processes on a job", value=p.busy)
        yield GaugeMetricFamily("kaihara_kf_queue_length", "Requests waiting for a free worker", value=p.waiting)
        yield CounterMetricFamily("kaihara_kf_worker_restarts", "Worker processes replaced", value=p.restarts)
        yield CounterMetricFamily("kaihara_kf_jobs", "Jobs finished by a worker", value=p.done)
        closed = CounterMetricFamily("kaihara_kf_connections_closed", "Connections the server closed, by reason",
                                     labels=("reason",))
        for reason, count in sorted(self.metrics.connections_closed.items()):
            closed.add_metric((reason,), count)
        yield closed
