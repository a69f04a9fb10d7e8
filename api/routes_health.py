"""Health and metrics: ``GET /livez``, ``GET /readyz``, ``GET /metrics`` (Prometheus).

``/livez`` answers from the event loop alone (it touches neither the store nor the workers), so it
stays fast while every worker is busy. ``/readyz`` is 200 when the store answers a query and every
lane (solver, tracking) has at least one warm worker alive, else 503 with the same body; it
reports each lane's ready and configured workers. ``HEAD /livez`` and ``HEAD /readyz`` answer the
status and headers of the ``GET`` without the body (for load balancers' probes).

The metrics carry no ``*_created`` series (``disable_created_metrics``: a timestamp per series
that nobody graphs) and no label value with a space (``session start`` is ``session_start``);
the worker replacements are counted from zero for every lane and reason.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    disable_created_metrics,
    generate_latest,
)
from pydantic import BaseModel
from starlette.responses import Response

from api.schemas import LivezOut, PoolOut, ReadyzOut
from api.store import SessionStore
from api.workers import WorkerPool

_LATENCY_BUCKETS_S = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30)

REPLACEMENT_REASONS = ("timeout", "crashed", "died", "start")
"""Why a worker is replaced (``api.worker_slots``): counted from zero for every lane."""


def label(value: str) -> str:
    """A label value without spaces.

    >>> label("session start")
    'session_start'
    """
    return "_".join(value.split())


class Metrics:
    """The service's Prometheus metrics, in a registry of their own (one per app)."""

    def __init__(self) -> None:
        disable_created_metrics()  # type: ignore[no-untyped-call]  # process-wide; idempotent
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter(
            "roadheader_http_requests",
            "HTTP requests answered, by route template and status.",
            ("method", "route", "status"),
            registry=self.registry,
        )
        self.latency = Histogram(
            "roadheader_http_request_duration_seconds",
            "Time to answer an HTTP request, by route template [s].",
            ("method", "route"),
            buckets=_LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.jobs = Histogram(
            "roadheader_solver_job_duration_seconds",
            "Wall time of a solver job in a worker, by kind and outcome [s].",
            ("kind", "outcome"),
            buckets=_LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.in_flight = Gauge(
            "roadheader_solver_jobs_in_flight",
            "Solver jobs admitted (running or waiting for a worker).",
            registry=self.registry,
        )
        self.workers_ready = Gauge(
            "roadheader_solver_workers_ready",
            "Warm solver workers alive.",
            registry=self.registry,
        )
        self.pool_ready = Gauge(
            "roadheader_pool_workers_ready",
            "Warm workers alive, by lane.",
            ("pool",),
            registry=self.registry,
        )
        self.pool_total = Gauge(
            "roadheader_pool_workers",
            "Workers configured, by lane.",
            ("pool",),
            registry=self.registry,
        )
        self.pool_in_flight = Gauge(
            "roadheader_pool_jobs_in_flight",
            "Jobs admitted (running or waiting for a worker), by lane.",
            ("pool",),
            registry=self.registry,
        )
        self.replacements = Counter(
            "roadheader_worker_replacements",
            "Workers replaced, by lane and reason (timeout, crashed, died, start).",
            ("pool", "reason"),
            registry=self.registry,
        )

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        self.requests.labels(method, route, str(status)).inc()
        self.latency.labels(method, route).observe(seconds)

    def observe_job(self, kind: str, seconds: float, outcome: str) -> None:
        self.jobs.labels(label(kind), label(outcome)).observe(seconds)

    def observe_replacement(self, pool: str, reason: str) -> None:
        self.replacements.labels(label(pool), label(reason)).inc()

    def track_pools(self, solver: WorkerPool, *others: WorkerPool) -> None:
        self.in_flight.set_function(lambda: solver.admitted)
        self.workers_ready.set_function(lambda: solver.ready)
        for pool in (solver, *others):
            self._track(pool)

    def _track(self, pool: WorkerPool) -> None:
        for reason in REPLACEMENT_REASONS:
            self.replacements.labels(label(pool.name), reason)  # 0 until the first one
        self.pool_ready.labels(pool.name).set_function(lambda: pool.ready)
        self.pool_total.labels(pool.name).set_function(lambda: pool.total)
        self.pool_in_flight.labels(pool.name).set_function(lambda: pool.admitted)


def _pool_out(pool: WorkerPool) -> PoolOut:
    return PoolOut(
        workers_ready=pool.ready,
        workers_total=pool.total,
        jobs_in_flight=pool.admitted,
        queue_limit=pool.queue_limit,
    )


def _head(answer: BaseModel, status: int) -> Response:
    """The answer to a HEAD: the GET's status, media type and length, no body."""
    length = len(answer.model_dump_json().encode())
    headers = {"Content-Length": str(length)}
    return Response(status_code=status, headers=headers, media_type="application/json")


def build(
    store: SessionStore, pool: WorkerPool, tracking: WorkerPool, metrics: Metrics
) -> APIRouter:
    """The health routes."""
    router = APIRouter(tags=["health"])

    @router.get(
        "/livez",
        response_model=LivezOut,
        operation_id="livez",
        summary="The process is alive",
    )
    async def livez() -> LivezOut:
        return LivezOut(status="alive")

    @router.head(
        "/livez",
        response_class=Response,
        operation_id="headLivez",
        summary="The process is alive (GET /livez without the body)",
    )
    async def livez_head() -> Response:
        return _head(LivezOut(status="alive"), 200)

    async def readiness() -> tuple[ReadyzOut, int]:
        store_ok = await asyncio.to_thread(store.ping)
        ready = store_ok and pool.ready > 0 and tracking.ready > 0
        answer = ReadyzOut(
            status="ready" if ready else "not_ready",
            store=store_ok,
            workers_ready=pool.ready,
            workers_total=pool.total,
            pools={p.name: _pool_out(p) for p in (pool, tracking)},
        )
        return answer, 200 if ready else 503

    @router.get(
        "/readyz",
        response_model=ReadyzOut,
        responses={503: {"model": ReadyzOut, "description": "Not ready (same body)."}},
        operation_id="readyz",
        summary="The store answers and every lane has a warm worker",
    )
    async def readyz(response: Response) -> ReadyzOut:
        answer, response.status_code = await readiness()
        return answer

    @router.head(
        "/readyz",
        response_class=Response,
        responses={503: {"description": "Not ready."}},
        operation_id="headReadyz",
        summary="Ready or not (GET /readyz without the body)",
    )
    async def readyz_head() -> Response:
        return _head(*await readiness())

    @router.get(
        "/metrics",
        operation_id="metrics",
        summary="Prometheus metrics",
        response_class=Response,
        responses={200: {"content": {CONTENT_TYPE_LATEST: {"schema": {"type": "string"}}}}},
    )
    async def metrics_text() -> Response:
        return Response(generate_latest(metrics.registry), media_type=CONTENT_TYPE_LATEST)

    return router
