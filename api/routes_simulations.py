"""``POST /v1/simulations``: one seeded closed-loop run against a simulated machine."""

from __future__ import annotations

import hashlib

from fastapi import APIRouter

from api import jobs
from api.problem_hints import hint_radians
from api.problems import responses
from api.schemas import (
    SimulationOut,
    SimulationRequestModel,
    plan_request_to_planner,
    prefixed_errors,
    simulation_to_planner,
)
from api.settings import Settings
from api.workers import WorkerPool
from planner.planning.search import solver_set


def build(pool: WorkerPool, settings: Settings) -> APIRouter:
    """The simulation route over ``pool``."""
    router = APIRouter(prefix="/v1", tags=["simulations"])

    @router.post(
        "/simulations",
        operation_id="createSimulation",
        response_model=SimulationOut,
        responses=responses(),
        summary="Run the closed loop against a simulated machine",
    )
    async def simulate(body: SimulationRequestModel) -> SimulationOut:
        """Plan from ``plan_request``, then for up to ``max_steps`` steps: the simulated
        machine (slip and UWB noise from ``noise``, seeded by ``seed``) reports its pose, the
        tracker (``controller``, ``filter``, ``replan``) answers a command, the machine drives
        it. Returns every step (true, measured, estimated and reference poses, the command) and
        the run's metrics; the same body always gives the same answer."""
        start = body.plan_request.start
        with hint_radians("plan_request.start", start), prefixed_errors("plan_request."):
            plan_request_to_planner(body.plan_request)
        config = simulation_to_planner(body)
        digest = hashlib.sha256(body.model_dump_json().encode()).hexdigest()
        pid = f"sim-{digest[:20]}"
        with hint_radians("plan_request.start", start), prefixed_errors("plan_request."):
            text = await pool.run(
                "simulation",
                settings.simulate_timeout_s,
                jobs.simulate_job,
                config,
                pid,
                bulk=True,  # never on every solver worker: a plan always finds one
                solvers=solver_set(config.request),
            )
        return SimulationOut.model_validate_json(text)

    return router
