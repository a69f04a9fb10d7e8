"""``POST /v1/plans`` and ``POST /v1/plans/compare``."""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, Query

from api import compare, jobs
from api.problem_hints import hint_radians
from api.problems import invalid, responses
from api.schemas import (
    CompareOut,
    CompareRequestModel,
    PlannerName,
    PlanOut,
    PlanRequestModel,
    plan_id_for,
    plan_request_to_planner,
)
from api.settings import Settings
from api.sweeps import ServiceCluster
from api.workers import WorkerError, WorkerPool
from planner.model.errors import PlannerError, SolverFailed
from planner.planning.search import solver_set


def build(pool: WorkerPool, settings: Settings, cluster: ServiceCluster | None = None) -> APIRouter:
    """The plan routes over ``pool``; a compare's variants on ``cluster`` when there is one."""
    router = APIRouter(prefix="/v1", tags=["plans"])
    timeout_s = settings.solve_timeout_s

    @router.post(
        "/plans",
        operation_id="createPlan",
        response_model=PlanOut,
        responses=responses(),
        summary="Plan a correction back onto the centre line",
    )
    async def create_plan(
        body: PlanRequestModel,
        planner: Annotated[
            PlannerName, Query(description="The optimiser (default) or a baseline.")
        ] = "optimal",
    ) -> PlanOut:
        """The plan with the least derived area that meets every limit and requirement.

        Poses, the head and rear points and the swept region are in the mine frame (x east,
        y north, metres; headings from +x, counter-clockwise, degrees).
        """
        request = plan_request_to_planner(body)
        pid = plan_id_for(body, planner)
        solvers = solver_set(request)
        with hint_radians("start", body.start):
            text = await pool.run(
                "plan", timeout_s, jobs.plan_job, request, planner, pid, solvers=solvers
            )
        return PlanOut.model_validate_json(text)

    @router.post(
        "/plans/compare",
        operation_id="comparePlans",
        response_model=CompareOut,
        responses=responses(),
        summary="Plan variants of one request side by side",
    )
    async def compare_plans(body: CompareRequestModel) -> CompareOut:
        """One row per variant, in order: the variant's overrides are deep-merged onto ``base``.

        A variant for which no plan exists gets ``metrics`` and ``plan`` null and an ``error``
        (plan-infeasible, solver-failed); a bad override fails the whole request with 422.
        """
        try:
            variants = compare.variants(body)  # the comparison shared with `roadheader compare`
        except compare.InvalidComparison as exc:
            raise invalid(exc.errors) from exc
        # At most bulk_limit variants of this request at once: a variant queues behind its
        # siblings here, unclocked, and the pool's queue wait only measures other requests' jobs
        # (else a long compare on a busy machine would shed itself).
        own = asyncio.Semaphore(pool.bulk_limit or 1)

        async def run(v: compare.Variant) -> str:
            async with own:
                return await pool.execute(
                    "plan",
                    timeout_s,
                    jobs.plan_job,
                    v.request,
                    v.planner,
                    v.plan_id,
                    bulk=True,  # at most solver_workers - 1 variants at once
                    solvers=solver_set(v.request),
                )

        results: list[str | BaseException]
        if cluster is not None:  # ROADHEADER_DASK_SCHEDULER: the cluster queues them itself
            calls = [(v.request, v.planner, v.plan_id) for v in variants]
            results = [*await cluster.map(jobs.plan_job, calls, timeout_s * len(variants))]
        else:
            async with pool.admission(len(variants)):
                results = await asyncio.gather(*(run(v) for v in variants), return_exceptions=True)
        rows = []
        for variant, result in zip(variants, results, strict=True):
            if isinstance(result, WorkerError) or (
                isinstance(result, SolverFailed) and result.retryable
            ):
                raise result  # the service's trouble, not the variant's: retry the request
            if isinstance(result, PlannerError):
                rows.append(compare.row(variant, result))
                continue
            if isinstance(result, BaseException):
                raise result
            rows.append(compare.row(variant, PlanOut.model_validate_json(result)))
        return CompareOut(rows=rows)

    return router
