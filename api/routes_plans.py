"""``POST /v1/plans`` and ``POST /v1/plans/compare``."""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, Query
from pydantic import ValidationError
from starlette.responses import Response

from api import workers
from api.problems import field_errors, invalid, planner_problem, responses
from api.schemas import (
    CompareOut,
    CompareRequestModel,
    CompareRowOut,
    FieldErrorOut,
    PlannerName,
    PlanOut,
    PlanRequestModel,
    merge,
    plan_id_for,
    prefixed_errors,
)
from api.settings import Settings
from api.workers import WorkerError, WorkerPool
from planner.errors import InvalidGeometry, InvalidParameter, PlannerError
from planner.problem import PlanRequest

JSON = "application/json"


def _variant_requests(
    body: CompareRequestModel,
) -> list[tuple[PlanRequestModel, PlanRequest]]:
    """Every variant's plan request (its overrides deep-merged onto the base), validated.

    Raises a 422 problem naming ``variants.N.<field>`` for every bad override.
    """
    with prefixed_errors("base."):
        body.base.to_planner()
    base = body.base.model_dump()
    errors: list[FieldErrorOut] = []
    out = []
    seen: set[str] = set()
    for i, variant in enumerate(body.variants):
        if variant.name in seen:
            errors.append(
                FieldErrorOut(
                    field=f"variants.{i}.name",
                    message=f"duplicate variant name {variant.name!r}",
                    type="duplicate",
                )
            )
        seen.add(variant.name)
        try:
            model = PlanRequestModel.model_validate(merge(base, variant.overrides()))
            out.append((model, model.to_planner()))
        except ValidationError as exc:
            errors += field_errors(exc.errors(), ("variants", i))
        except (InvalidParameter, InvalidGeometry) as exc:
            errors.append(
                FieldErrorOut(
                    field=f"variants.{i}.{exc.field}",
                    message=exc.message,
                    type=type(exc).__name__,
                )
            )
    if errors:
        raise invalid(errors)
    return out


def build(pool: WorkerPool, settings: Settings) -> APIRouter:
    """The plan routes over ``pool``."""
    router = APIRouter(prefix="/v1", tags=["plans"])
    timeout_s = settings.solve_timeout_s

    @router.post(
        "/plans",
        response_model=PlanOut,
        responses=responses(),
        summary="Plan a correction back onto the centre line",
    )
    async def create_plan(
        body: PlanRequestModel,
        planner: Annotated[
            PlannerName, Query(description="The optimiser (default) or a baseline.")
        ] = "optimal",
    ) -> Response:
        """The plan with the least derived area that meets every limit and requirement.

        Poses, the head and rear points and the swept region are in the mine frame (x east,
        y north, metres; headings from +x, counter-clockwise, degrees).
        """
        request = body.to_planner()
        pid = plan_id_for(body, planner)
        text = await pool.run("plan", timeout_s, workers.plan_job, request, planner, pid)
        return Response(text, media_type=JSON)

    @router.post(
        "/plans/compare",
        response_model=CompareOut,
        responses=responses(),
        summary="Plan variants of one request side by side",
    )
    async def compare_plans(body: CompareRequestModel) -> CompareOut:
        """One row per variant, in order: the variant's overrides are deep-merged onto ``base``.

        A variant for which no plan exists gets ``metrics`` and ``plan`` null and an ``error``
        (plan-infeasible, solver-failed); a bad override fails the whole request with 422.
        """
        requests = _variant_requests(body)
        async with pool.admission(len(requests)):
            results = await asyncio.gather(
                *(
                    pool.execute(
                        "plan",
                        timeout_s,
                        workers.plan_job,
                        request,
                        variant.planner,
                        plan_id_for(model, variant.planner),
                    )
                    for variant, (model, request) in zip(body.variants, requests, strict=True)
                ),
                return_exceptions=True,
            )
        rows = []
        for variant, result in zip(body.variants, results, strict=True):
            if isinstance(result, WorkerError):
                raise result
            if isinstance(result, PlannerError):
                problem, _ = planner_problem(None, result, settings.retry_after_s)
                rows.append(
                    CompareRowOut(
                        name=variant.name,
                        planner=variant.planner,
                        metrics=None,
                        plan=None,
                        error=problem,
                    )
                )
                continue
            if isinstance(result, BaseException):
                raise result
            plan = PlanOut.model_validate_json(result)
            rows.append(
                CompareRowOut(
                    name=variant.name,
                    planner=variant.planner,
                    metrics=plan.metrics,
                    plan=plan,
                )
            )
        return CompareOut(rows=rows)

    return router
