"""The worker lanes with real worker processes: liveness, warm replacements, the tracking lane.

What is shown here, against an app whose pools run real forkserver workers: a worker killed with
``kill -9`` while idle is noticed within about a second, ``/readyz`` says so and recovers, and the
next plans succeed; a worker that overran its deadline comes back with every solver its
predecessor had built, before it counts as ready; measurements answer at once while maximum-size
simulations hold the solver lane, and a plan still finds a solver worker; a plan for a step
limit the worker has not built yet builds its solvers as a job of its own, outside the plan's
deadline, once per worker.
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI

from api.client import AsyncRoadheaderClient, ProblemError
from api.main import create_app
from api.workers import WorkerPool, WorkerTimeout
from planner.planning.nlp import cached_solvers, get_nlp
from planner.planning.search import solvers_for
from tests.api.conftest import (
    AWAY_ZONE,
    BEND_ROADWAY,
    PLAN_BODY,
    TRACKING_PLAN_REQUEST,
    WORKED_START,
    raw,
    running,
    settings_for,
    wait_ready,
)

pytestmark = [pytest.mark.anyio, pytest.mark.slow]

NOTICE_S = 1.5  # [s] a dead worker must be off /readyz within this
MAX_SIMULATION: dict[str, Any] = {
    "plan_request": TRACKING_PLAN_REQUEST,
    "filter": {"kind": "svd-ukf"},
    # the largest run the service takes: 200 steps from the corridor's edge, 30 deg off
    "start_offset": {"lateral_m": 1.3, "heading_deg": 30.0},
    "max_steps": 200,
}


def solver_cache_job() -> tuple[int, list[tuple[int, str]]]:
    """In a worker: its pid and the solvers it has built."""
    return os.getpid(), cached_solvers()


def sleepy_job() -> None:
    """In a worker: a job that never ends in time."""
    time.sleep(60.0)


def unbuilt_solver_job() -> tuple[int, float]:
    """In a worker: a job that needs a solver no worker warms (``SolversNotBuilt`` until the
    pool has built it), then holds its worker a little; its pid and the solver's build time."""
    nlp = get_nlp(7, "main")
    time.sleep(1.0)
    return os.getpid(), nlp.build_time_s


@asynccontextmanager
async def app_with(tmp_path: Path, **overrides: Any) -> AsyncIterator[tuple[FastAPI, Any]]:
    app = create_app(settings_for(tmp_path, **overrides))
    async with running(app) as client:
        await wait_ready(client)
        for lane in ("solver", "tracking"):  # every worker warm, not just one
            total = (await _pools(client))[1][lane]["workers_total"]
            await _wait_for(client, lane, total, 240.0)
        yield app, client


async def _pools(client: AsyncRoadheaderClient) -> tuple[int, dict[str, Any]]:
    response = await raw(client).get("/readyz")
    return response.status_code, response.json()["pools"]


async def _wait_for(client: AsyncRoadheaderClient, lane: str, ready: int, within_s: float) -> float:
    """Seconds until /readyz reports ``ready`` warm workers in ``lane``."""
    t0 = time.monotonic()
    while True:
        _, pools = await _pools(client)
        if pools[lane]["workers_ready"] == ready:
            return time.monotonic() - t0
        assert time.monotonic() - t0 < within_s, f"{lane}: {pools[lane]} after {within_s} s"
        await asyncio.sleep(0.02)


async def test_an_idle_worker_killed_is_noticed_replaced_and_the_next_plans_succeed(
    tmp_path: Path,
) -> None:
    async with app_with(tmp_path, solver_workers=2, warm_steps=(15,)) as (app, client):
        pool: WorkerPool = app.state.pool
        status, pools = await _pools(client)
        assert status == 200
        assert pools["solver"]["workers_ready"] == pools["solver"]["workers_total"] == 2
        assert pools["tracking"]["workers_ready"] == pools["tracking"]["workers_total"] == 1
        victim = pool.pids()[0]
        os.kill(victim, signal.SIGKILL)
        # plans sent at once, before anything has noticed, are not lost to the dead worker
        at_once = asyncio.gather(*(raw(client).post("/v1/plans", json=PLAN_BODY) for _ in range(2)))
        assert await _wait_for(client, "solver", 1, NOTICE_S) < NOTICE_S
        status, pools = await _pools(client)
        assert status == 200  # one warm solver worker is enough to serve
        assert [p.status_code for p in await at_once] == [200, 200]
        await _wait_for(client, "solver", 2, 60.0)  # replaced and warm again
        assert victim not in pool.pids() and len(pool.pids()) == 2
        plans = await asyncio.gather(
            *(raw(client).post("/v1/plans", json=PLAN_BODY) for _ in range(4))
        )
        assert [p.status_code for p in plans] == [200] * 4, [p.text for p in plans]

        # the tracking lane is watched alike; without it the service is not ready
        tracking: WorkerPool = app.state.tracking
        os.kill(tracking.pids()[0], signal.SIGKILL)
        await _wait_for(client, "tracking", 0, NOTICE_S)
        status, _ = await _pools(client)
        assert status == 503
        await _wait_for(client, "tracking", 1, 60.0)
        created = await client.create_session({"plan_request": TRACKING_PLAN_REQUEST})
        answer = await client.send_measurement(created.session_id, 1, WORKED_START)
        assert answer.status == "executing"
        metrics = (await raw(client).get("/metrics")).text
        assert 'roadheader_worker_replacements_total{pool="solver",reason="died"} 1.0' in metrics
        assert 'roadheader_worker_replacements_total{pool="tracking",reason="died"} 1.0' in metrics
        assert 'roadheader_pool_workers_ready{pool="solver"} 2.0' in metrics


async def test_a_timed_out_workers_replacement_is_warm_before_it_counts(tmp_path: Path) -> None:
    async with app_with(tmp_path, solver_workers=1, warm_steps=(15,)) as (app, client):
        pool: WorkerPool = app.state.pool
        pid, built = await pool.run("probe", 10.0, solver_cache_job)
        assert (15, "main") in built  # what warm_up(15) builds, whatever that is
        with pytest.raises(WorkerTimeout):
            await pool.run("plan", 0.5, sleepy_job)
        # the replacement does not count until it is warm
        status, pools = await _pools(client)
        assert (status, pools["solver"]["workers_ready"]) == (503, 0)
        await _wait_for(client, "solver", 1, 60.0)
        new_pid, rebuilt = await pool.run("probe", 10.0, solver_cache_job)
        assert new_pid != pid
        assert rebuilt == built  # every solver of the warm steps, before its first job
        assert (await client.plan(PLAN_BODY)).metrics.transition_steps > 0
        metrics = (await raw(client).get("/metrics")).text
        assert 'roadheader_worker_replacements_total{pool="solver",reason="timeout"} 1.0' in metrics


async def test_measurements_stay_fast_while_maximum_simulations_fill_the_solver_lane(
    tmp_path: Path,
) -> None:
    async with app_with(
        tmp_path,
        solver_workers=2,
        warm_steps=(20,),
        queue_wait_s=120.0,  # the second simulation waits for the first, however slow
        simulate_timeout_s=300.0,
    ) as (app, client):
        pool: WorkerPool = app.state.pool
        session = await client.create_session(
            {"plan_request": TRACKING_PLAN_REQUEST, "horizon_steps": 200}
        )
        simulations = [
            asyncio.create_task(raw(client).post("/v1/simulations", json=MAX_SIMULATION))
            for _ in range(2)
        ]
        # until the first simulation runs in a worker and the second waits for its place
        deadline = time.monotonic() + 60.0
        while not (pool.admitted == 2 and pool.running == 1):
            assert time.monotonic() < deadline, (pool.admitted, pool.running)
            await asyncio.sleep(0.01)
        latencies, statuses = [], []
        pose = dict(WORKED_START)
        for sequence in range(1, 21):
            t0 = time.perf_counter()
            response = await raw(client).post(
                f"/v1/sessions/{session.session_id}/measurements",
                json={"sequence": sequence, "pose": pose},
            )
            latencies.append(time.perf_counter() - t0)
            statuses.append(response.status_code)
            if response.status_code == 200 and response.json()["status"] != "executing":
                break
        # a plan finds the solver worker the simulations may not take
        plan = await raw(client).post("/v1/plans", json=PLAN_BODY, params={"planner": "arc"})
        _, pools = await _pools(client)
        assert pools["solver"]["jobs_in_flight"] == 2, "the simulations ended too soon to tell"
        assert not any(s.done() for s in simulations)
        assert set(statuses) == {200}, statuses
        # quick on a loaded test machine; bench/service_bench.py measures the percentiles
        assert sorted(latencies)[len(latencies) // 2] < 0.25, latencies
        assert max(latencies) < 2.0, latencies
        assert plan.status_code == 200, plan.text  # answered while both simulations ran (above)
        for task in simulations:  # not waited for: the app's end stops their workers
            task.cancel()
        await asyncio.gather(*simulations, return_exceptions=True)


async def test_simulations_that_leave_the_corridor_are_422_naming_the_field(
    tmp_path: Path,
) -> None:
    async with app_with(tmp_path, warm_steps=()) as (_, client):
        body = {**MAX_SIMULATION, "start_offset": {"lateral_m": 10.0, "heading_deg": 30.0}}
        with pytest.raises(ProblemError) as info:
            await client.simulate(body)
        assert info.value.status == 422
        assert [e.field for e in info.value.errors] == ["start_offset.lateral_m"]
        too_long = {**MAX_SIMULATION, "max_steps": 201}
        with pytest.raises(ProblemError) as info:
            await client.simulate(too_long)
        assert [e.field for e in info.value.errors] == ["max_steps"]
        variants = [{"name": f"v{i}", "planner": "arc"} for i in range(9)]
        with pytest.raises(ProblemError) as info:
            await client.compare({"base": PLAN_BODY, "variants": variants})
        assert [e.field for e in info.value.errors] == ["variants"]


async def test_a_plan_for_an_unbuilt_step_limit_builds_outside_its_deadline(tmp_path: Path) -> None:
    """Solver builds never count against a request's deadline (issue 8)."""
    body = {**PLAN_BODY, "limits": {"max_steps": 25}}
    async with app_with(tmp_path, solver_workers=1, warm_steps=()) as (app, client):
        pool: WorkerPool = app.state.pool
        _, before = await pool.run("probe", 10.0, solver_cache_job)
        assert before == []  # nothing warmed: the plan below needs every one of its solvers
        first = await client.plan(body)
        _, after = await pool.run("probe", 10.0, solver_cache_job)
        # built by the worker that planned: what a feasible plan can use, not the diagnosis's
        # probes (an infeasible request's, built when one needs them: the test below)
        assert set(solvers_for(25, probes=False)) <= set(after)
        assert not set(solvers_for(25)) <= set(after)
        second = await client.plan(body)
        assert second.model_dump(exclude={"solver"}) == first.model_dump(exclude={"solver"})
        metrics = (await raw(client).get("/metrics")).text
        # one build job, then two plan jobs that each found their solvers built
        assert 'roadheader_solver_job_duration_seconds_count{kind="warm-up",outcome="ok"} 1.0' in (
            metrics
        )
        assert 'roadheader_solver_job_duration_seconds_count{kind="plan",outcome="ok"} 2.0' in (
            metrics
        )


async def test_a_plan_on_a_bend_with_zones_builds_its_solver_set_outside_its_deadline(
    tmp_path: Path,
) -> None:
    """The bend and zone solvers are a solver set of their own (``search.solver_set``): a worker
    warmed for straight roadways builds them as a warm-up job, not inside the plan's deadline."""
    body = {**PLAN_BODY, "roadway": BEND_ROADWAY, "keep_out": [AWAY_ZONE]}
    async with app_with(tmp_path, solver_workers=1, warm_steps=(15,)) as (app, client):
        pool: WorkerPool = app.state.pool
        await client.plan(body)
        _, after = await pool.run("probe", 10.0, solver_cache_job)
        wanted = set(solvers_for(15, bend=True, probes=False))
        wanted |= set(solvers_for(15, bend=True, zones=True, probes=False))
        assert wanted <= set(after)
        metrics = (await raw(client).get("/metrics")).text
        assert 'roadheader_solver_job_duration_seconds_count{kind="warm-up",outcome="ok"} 1.0' in (
            metrics
        )


async def test_an_infeasible_plan_builds_the_diagnosis_probes_outside_its_deadline(
    tmp_path: Path,
) -> None:
    """The step-count diagnosis's solvers are built only when an infeasible request needs them,
    as a build job of their own (the plan job stops with ``SolversNotBuilt`` and runs again):
    the answer is the one a worker that built every solver at its start gives."""
    body = {
        **PLAN_BODY,
        "limits": {"max_steps": 25},
        "requirements": {"head_may_cross_centre_line": False},
    }
    answers = []
    for warm in ((25,), ()):
        (directory := tmp_path / f"warm-{len(warm)}").mkdir()
        async with app_with(directory, solver_workers=1, warm_steps=warm) as (app, client):
            pool: WorkerPool = app.state.pool
            response = await raw(client).post("/v1/plans", json=body)
            _, after = await pool.run("probe", 10.0, solver_cache_job)
            metrics = (await raw(client).get("/metrics")).text
        assert response.status_code == 422, response.text
        answers.append({k: v for k, v in response.json().items() if k != "request_id"})
        assert set(solvers_for(25)) <= set(after)  # the probes too, now
    assert answers[0] == answers[1]
    assert answers[0]["blocking"]
    count = "roadheader_solver_job_duration_seconds_count"
    assert f'{count}{{kind="warm-up",outcome="ok"}} 2.0' in metrics  # the set, then its probes
    assert f'{count}{{kind="plan",outcome="needs-solvers"}} 1.0' in metrics
    # the planner's verdict (a job's planner error is its "error" outcome) once, after the build
    assert f'{count}{{kind="plan",outcome="error"}} 1.0' in metrics


async def test_a_bulk_job_that_needs_a_solver_keeps_its_place_while_it_is_built(
    tmp_path: Path,
) -> None:
    """A bulk job (a simulation's kind) stopped by ``SolversNotBuilt`` runs again after the
    build on the place it had: the bulk limit holds all along, and the place is freed once."""
    async with app_with(tmp_path, solver_workers=2, warm_steps=()) as (app, client):
        pool: WorkerPool = app.state.pool
        assert pool.bulk_limit == 1 and pool._bulk is not None
        job = asyncio.create_task(pool.run("simulate", 60.0, unbuilt_solver_job, bulk=True))
        # (time, free places), polled: 1 until the job takes its place
        free: list[tuple[float, int]] = []
        while not job.done():
            free.append((time.monotonic(), pool._bulk._value))
            await asyncio.sleep(0.005)
        done_at = time.monotonic()
        pid, build_s = await job
        assert build_s > 0.0 and pid in pool.pids()
        places = [value for _, value in free]
        taken = free[places.index(0) :]
        # The job's end frees the place a loop iteration or two before the job's task is done,
        # so the last polls may see it free; freed at the first run's end instead, it would be
        # free through the build and the second run, which holds its worker for 1 s.
        freed = [t for t, value in taken if value == 1]
        if freed:
            assert all(value == 1 for t, value in taken if t >= freed[0]), "taken twice"
            assert done_at - freed[0] < 0.5, "the place was free during the build or the rerun"
        assert pool._bulk._value == 1  # freed once at the end, not before and not twice
        metrics = (await raw(client).get("/metrics")).text
    count = "roadheader_solver_job_duration_seconds_count"
    assert f'{count}{{kind="simulate",outcome="needs-solvers"}} 1.0' in metrics
    assert f'{count}{{kind="simulate",outcome="ok"}} 1.0' in metrics
