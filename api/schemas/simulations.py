"""Simulations on the server: the ``POST /v1/simulations`` body
(``roadheader_client.models.simulations``) to the planner's ``SimulationConfig``, and the run's
answer from its ``SimulationResult``."""

from __future__ import annotations

import math

from api.schemas.plans import plan_out, plan_request_to_planner
from api.schemas.tracker import (
    check_out,
    command_out,
    faults_out,
    filter_to_planner,
    gains_to_planner,
    gate_to_planner,
    pose_array_out,
    pose_error_out,
    replan_to_planner,
    step_policy_to_planner,
)
from planner.sim.plant import NoiseModel
from planner.sim.simulation import CLEAN_BAND, NOISY_BAND, SimulationConfig, SimulationResult
from roadheader_client.models.simulations import (
    NoiseModelIn,
    SimulationMetricsOut,
    SimulationOut,
    SimulationRequestModel,
    SimulationStepOut,
)
from roadheader_client.models.tracker import EstimateOut


def noise_to_planner(noise: NoiseModelIn) -> NoiseModel:
    """The planner's ``NoiseModel`` of ``noise`` (the heading sigma in radians)."""
    return NoiseModel(
        slip_mode=noise.slip_mode,
        slip_low=noise.slip_low,
        slip_high=noise.slip_high,
        nominal_slip=noise.nominal_slip,
        measurement_noise=noise.measurement_noise,
        position_sigma_m=noise.position_sigma_m,
        heading_sigma_rad=math.radians(noise.heading_sigma_deg),
    )


def simulation_to_planner(body: SimulationRequestModel) -> SimulationConfig:
    """The simulation configuration; raises planner InvalidParameter/InvalidGeometry."""
    o = body.start_offset
    return SimulationConfig(
        request=plan_request_to_planner(body.plan_request),
        gains=gains_to_planner(body.controller),
        filter=filter_to_planner(body.filter),
        noise=noise_to_planner(body.noise),
        replan=replan_to_planner(body.replan),
        step_policy=step_policy_to_planner(body.step_policy),
        gate=gate_to_planner(body.gate),
        steps=body.max_steps,
        start_offset=(o.lateral_m, o.along_m, math.radians(o.heading_deg)),
        band=NOISY_BAND if body.noise.measurement_noise else CLEAN_BAND,
        seed=body.seed,
    )


def simulation_out(result: SimulationResult, plan_id: str) -> SimulationOut:
    """The wire answer of one closed-loop run."""
    step_s = result.config.request.limits.step_duration_s
    return SimulationOut(
        plan=plan_out(result.plan, plan_id),
        steps=[
            SimulationStepOut(
                k=s.k,
                true_pose=pose_array_out(s.true_pose),
                measured_pose=pose_array_out(s.measured_pose),
                estimate=EstimateOut(
                    pose=pose_array_out(s.estimate),
                    slip_left=s.output.slip.left,
                    slip_right=s.output.slip.right,
                ),
                reference=pose_array_out(s.reference),
                true_error=pose_error_out(s.true_error),
                command=command_out(s.output.command, step_s),
                reference_index=s.output.reference_index,
                replanned=s.output.replanned,
                status=s.output.status,
                true_slip_left=s.true_slip.left,
                true_slip_right=s.true_slip.right,
                measurement=check_out(s.output.measurement),
                faults=faults_out(s.output.faults),
            )
            for s in result.steps
        ],
        metrics=SimulationMetricsOut.model_validate(result.metrics),
    )
