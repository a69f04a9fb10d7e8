"""The service's edge: API key, body limit, load shedding, the solver budget, health, metrics,
request ids, the OpenAPI document, the sync client and the lazy ``api.main:app``."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator, MutableMapping
from pathlib import Path
from typing import Any

import httpx
import pytest
from anyio.from_thread import BlockingPortal, start_blocking_portal
from fastapi import FastAPI

from api import jobs
from api.client import AsyncRoadheaderClient, ProblemError, RoadheaderClient
from api.main import LazyApp, create_app
from api.problems import PROBLEM_BASE, PROBLEMS
from planner.model.problem import PlanRequest
from tests.api.conftest import BASE_URL, PLAN_BODY, raw, service, settings_for

pytestmark = pytest.mark.anyio

KEY = "s3cret-key"
LIMIT_BYTES = 4096


def sleepy_plan_job(request: PlanRequest, planner: str, plan_id: str) -> str:
    """Stands in for ``jobs.plan_job`` in a worker: a solve that never returns in time."""
    time.sleep(60.0)
    return "{}"


@pytest.fixture(scope="module")
async def keyed(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[AsyncRoadheaderClient]:
    """An app with an API key, a small body limit, a 1 s solve budget and a quick worker."""
    directory = tmp_path_factory.mktemp("edge")
    async with service(
        directory, api_key=KEY, max_body_bytes=LIMIT_BYTES, warm_steps=(), solve_timeout_s=1.0
    ) as c:
        yield c


def _anonymous(client: AsyncRoadheaderClient) -> httpx.AsyncClient:
    return raw(client)


async def test_v1_needs_the_api_key(keyed: AsyncRoadheaderClient) -> None:
    anonymous = _anonymous(keyed)
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"X-API-Key": "wrong"}):
        response = await anonymous.post(
            "/v1/plans", params={"planner": "arc"}, json=PLAN_BODY, headers=headers
        )
        assert response.status_code == 401, headers
        assert response.headers["content-type"] == "application/problem+json"
        assert response.headers["www-authenticate"] == "Bearer"
        assert response.json()["type"] == PROBLEM_BASE + "unauthorized"
    # malformed JSON from a stranger is still 401, not 422
    response = await anonymous.post("/v1/plans", content=b"{", headers={})
    assert response.status_code == 401
    for headers in ({"Authorization": f"Bearer {KEY}"}, {"X-API-Key": KEY}):
        response = await anonymous.post(
            "/v1/plans", params={"planner": "arc"}, json=PLAN_BODY, headers=headers
        )
        assert response.status_code == 200, headers
    # the typed client sends the bearer key
    assert (await keyed.plan(PLAN_BODY, planner="arc")).planner == "arc"


async def test_health_docs_and_metrics_stay_open(keyed: AsyncRoadheaderClient) -> None:
    anonymous = _anonymous(keyed)
    for path in ("/livez", "/readyz", "/metrics", "/openapi.json", "/docs"):
        assert (await anonymous.get(path)).status_code == 200, path


async def test_a_body_over_the_limit_is_413(keyed: AsyncRoadheaderClient) -> None:
    anonymous = _anonymous(keyed)
    headers = {"X-API-Key": KEY, "content-type": "application/json"}
    big = json.dumps({**PLAN_BODY, "padding": "x" * LIMIT_BYTES}).encode()
    response = await anonymous.post("/v1/plans", content=big, headers=headers)
    assert response.status_code == 413
    assert response.json()["type"] == PROBLEM_BASE + "payload-too-large"

    async def chunks() -> AsyncIterator[bytes]:  # no Content-Length: counted while streaming
        for _ in range(4):
            yield b" " * (LIMIT_BYTES // 2)

    response = await anonymous.post("/v1/plans", content=chunks(), headers=headers)
    assert response.status_code == 413
    # just under the limit is read and validated as usual
    small = json.dumps({**PLAN_BODY, "padding": "x"}).encode()
    response = await anonymous.post("/v1/plans", content=small, headers=headers)
    assert response.status_code == 422
    assert "padding" in [e["field"] for e in response.json()["errors"]]


async def test_a_solve_over_budget_is_503_and_the_worker_is_replaced(
    keyed: AsyncRoadheaderClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(jobs, "plan_job", sleepy_plan_job)
    solve = asyncio.create_task(keyed.plan(PLAN_BODY, planner="arc"))
    deadline = time.perf_counter() + 10.0
    while (await keyed.readyz()).pools["solver"].jobs_in_flight == 0:  # until it is admitted
        assert time.perf_counter() < deadline and not solve.done()
        await asyncio.sleep(0.01)
    t0 = time.perf_counter()
    assert (await keyed.livez()).status == "alive"  # the loop answers during the solve
    assert time.perf_counter() - t0 < 0.5
    with pytest.raises(ProblemError) as info:
        await solve
    assert info.value.status == 503
    assert info.value.kind == "solver-timeout"
    assert info.value.retry_after_s is not None and info.value.retry_after_s >= 1
    monkeypatch.undo()
    # a fresh worker takes over; the hung one is gone
    deadline = time.perf_counter() + 30.0
    while (await keyed.readyz()).status != "ready":
        assert time.perf_counter() < deadline
        await asyncio.sleep(0.05)
    assert (await keyed.plan(PLAN_BODY, planner="arc")).planner == "arc"


async def test_load_beyond_the_queue_is_shed_with_503(tmp_path: Path) -> None:
    async with service(tmp_path, queue_limit=0, warm_steps=()) as client:
        response = await raw(client).post("/v1/plans", json=PLAN_BODY)
        assert response.status_code == 503
        assert response.headers["retry-after"] == "2"
        assert response.json()["type"] == PROBLEM_BASE + "overloaded"
        # health does not queue behind solves
        assert (await client.livez()).status == "alive"


async def test_request_ids_are_echoed_or_made(keyed: AsyncRoadheaderClient) -> None:
    anonymous = _anonymous(keyed)
    response = await anonymous.get("/livez", headers={"X-Request-ID": "abc-123"})
    assert response.headers["x-request-id"] == "abc-123"
    made = (await anonymous.get("/livez")).headers["x-request-id"]
    assert len(made) == 32
    problem = await anonymous.get(
        "/v1/sessions/x", headers={"X-Request-ID": "rid-9", "X-API-Key": KEY}
    )
    assert problem.json()["request_id"] == "rid-9"
    bad = await anonymous.get("/livez", headers={"X-Request-ID": "no spaces allowed"})
    assert bad.headers["x-request-id"] != "no spaces allowed"


async def test_metrics_count_requests_by_route(keyed: AsyncRoadheaderClient) -> None:
    anonymous = _anonymous(keyed)
    await anonymous.get("/v1/sessions/ses-a", headers={"X-API-Key": KEY})
    await anonymous.get("/v1/sessions/ses-b", headers={"X-API-Key": KEY})
    text = (await anonymous.get("/metrics")).text
    assert 'route="/v1/sessions/{session_id}",status="404"' in text
    assert "ses-a" not in text  # route templates, not paths
    assert "roadheader_solver_jobs_in_flight" in text
    assert "roadheader_solver_workers_ready 1.0" in text


async def test_openapi_documents_every_operation_and_problem(keyed: AsyncRoadheaderClient) -> None:
    schema = (await _anonymous(keyed).get("/openapi.json")).json()
    paths = schema["paths"]
    assert {
        "/v1/plans",
        "/v1/plans/compare",
        "/v1/sessions",
        "/v1/sessions/{session_id}",
        "/v1/sessions/{session_id}/measurements",
        "/v1/simulations",
        "/livez",
        "/readyz",
        "/metrics",
    } <= set(paths)
    assert "ProblemOut" in schema["components"]["schemas"]
    plan_responses = paths["/v1/plans"]["post"]["responses"]
    assert {"200", "401", "413", "422", "503"} <= set(plan_responses)
    assert "application/problem+json" in plan_responses["422"]["content"]
    assert "409" in paths["/v1/sessions/{session_id}/measurements"]["post"]["responses"]
    assert len({PROBLEM_BASE + k for k in PROBLEMS}) == len(PROBLEMS)


class PortalTransport(httpx.BaseTransport):
    """A blocking transport into an ASGI app that runs on an event loop in another thread."""

    def __init__(self, app: FastAPI, portal: BlockingPortal) -> None:
        self.inner = httpx.ASGITransport(app=app)
        self.portal = portal

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        async def forward() -> httpx.Response:
            response = await self.inner.handle_async_request(request)
            content = await response.aread()
            return httpx.Response(response.status_code, headers=response.headers, content=content)

        return self.portal.call(forward)


def test_the_sync_client_covers_the_contract(tmp_path: Path) -> None:
    app = create_app(settings_for(tmp_path, warm_steps=()))
    with (
        start_blocking_portal("asyncio") as portal,
        portal.wrap_async_context_manager(app.router.lifespan_context(app)),
        RoadheaderClient(BASE_URL, transport=PortalTransport(app, portal)) as client,
    ):
        deadline = time.perf_counter() + 30.0
        while client.readyz().status != "ready":
            assert time.perf_counter() < deadline
            time.sleep(0.05)
        assert client.livez().status == "alive"
        plan = client.plan(PLAN_BODY, planner="arc")
        assert plan.metrics.transition_steps > 0
        rows = client.compare({"base": PLAN_BODY, "variants": [{"name": "a", "planner": "arc"}]})
        assert rows.rows[0].plan is not None
        with pytest.raises(ProblemError) as info:
            client.get_session("ses-none")
        assert info.value.status == 404


async def test_the_lazy_app_builds_from_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("ROADHEADER_DATABASE_PATH", str(tmp_path / "env.sqlite3"))
    monkeypatch.setenv("ROADHEADER_WARM_STEPS", "[]")
    monkeypatch.setenv("ROADHEADER_API_KEY", KEY)
    lazy = LazyApp()
    app: Any = lazy
    # the lifespan of the built app runs through the lazy one, as under uvicorn
    async with Lifespan(lazy):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url=BASE_URL) as http:
            assert (await http.get("/livez")).status_code == 200
            assert (await http.get("/v1/sessions/x")).status_code == 401
    assert (tmp_path / "env.sqlite3").exists()


class Lifespan:
    """Drive an ASGI app's lifespan protocol (startup on enter, shutdown on exit)."""

    def __init__(self, app: LazyApp) -> None:
        self.app = app
        self.inbox: asyncio.Queue[MutableMapping[str, Any]] = asyncio.Queue()
        self.outbox: asyncio.Queue[MutableMapping[str, Any]] = asyncio.Queue()

    async def __aenter__(self) -> None:
        scope = {"type": "lifespan", "asgi": {"version": "3.0"}, "state": {}}
        self.task = asyncio.create_task(self.app(scope, self.inbox.get, self.outbox.put))
        await self.inbox.put({"type": "lifespan.startup"})
        assert (await self.outbox.get())["type"] == "lifespan.startup.complete"

    async def __aexit__(self, *exc: object) -> None:
        await self.inbox.put({"type": "lifespan.shutdown"})
        assert (await self.outbox.get())["type"] == "lifespan.shutdown.complete"
        await self.task
