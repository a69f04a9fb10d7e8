"""Wire models of ``POST /v1/simulations``: one seeded closed-loop run against the simulated
machine (its noise, the true start's offset), and the answer with every step and the run's
metrics."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from api.schemas.base import INTEGRAL, PoseOut, Wire
from api.schemas.plans import PlanOut, PlanRequestModel, plan_out
from api.schemas.tracker import (
    CommandOut,
    ControllerModel,
    EstimateOut,
    FaultOut,
    FilterModel,
    GateModel,
    MeasurementCheckOut,
    PoseErrorOut,
    Ratio,
    ReplanModel,
    Sigma,
    StepPolicyModel,
    TrackerStatus,
    check_out,
    command_out,
    faults_out,
    pose_array_out,
    pose_error_out,
)
from planner.sim.plant import NoiseModel
from planner.sim.simulation import CLEAN_BAND, NOISY_BAND, SimulationConfig, SimulationResult

# --- the request -------------------------------------------------------------------------------

_DEFAULT_NOISE = NoiseModel()


class NoiseModelIn(Wire):
    """Process (slip) and measurement (UWB) noise of the simulated machine (``NoiseModel``)."""

    slip_mode: Literal["random", "bias", "nominal"] = _DEFAULT_NOISE.slip_mode
    slip_low: Ratio = _DEFAULT_NOISE.slip_low
    slip_high: Ratio = _DEFAULT_NOISE.slip_high
    nominal_slip: Ratio = _DEFAULT_NOISE.nominal_slip
    measurement_noise: bool = _DEFAULT_NOISE.measurement_noise
    position_sigma_m: Sigma = _DEFAULT_NOISE.position_sigma_m
    heading_sigma_deg: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=57.0)] = math.degrees(
        _DEFAULT_NOISE.heading_sigma_rad
    )

    def to_planner(self) -> NoiseModel:
        return NoiseModel(
            slip_mode=self.slip_mode,
            slip_low=self.slip_low,
            slip_high=self.slip_high,
            nominal_slip=self.nominal_slip,
            measurement_noise=self.measurement_noise,
            position_sigma_m=self.position_sigma_m,
            heading_sigma_rad=math.radians(self.heading_sigma_deg),
        )


class StartOffsetModel(Wire):
    """True start minus planned start, in the planned start's frame."""

    lateral_m: Annotated[float, Field(allow_inf_nan=False, ge=-10.0, le=10.0)] = 0.0
    along_m: Annotated[float, Field(allow_inf_nan=False, ge=-10.0, le=10.0)] = 0.0
    heading_deg: Annotated[float, Field(allow_inf_nan=False, ge=-30.0, le=30.0)] = 0.0


MAX_SIMULATION_STEPS = 200
"""Longest closed-loop run ``POST /v1/simulations`` accepts [steps]."""


class SimulationRequestModel(Wire):
    """Body of ``POST /v1/simulations``: one seeded closed-loop run."""

    plan_request: PlanRequestModel
    controller: ControllerModel = ControllerModel()
    filter: FilterModel = FilterModel()
    noise: NoiseModelIn = NoiseModelIn()
    replan: ReplanModel = ReplanModel()
    step_policy: StepPolicyModel = StepPolicyModel()
    gate: GateModel = GateModel()
    start_offset: StartOffsetModel = StartOffsetModel()
    seed: Annotated[int, Field(ge=0, le=2**32 - 1), INTEGRAL] = 0
    max_steps: Annotated[int, Field(ge=1, le=MAX_SIMULATION_STEPS), INTEGRAL] = 30

    def to_planner(self) -> SimulationConfig:
        """The simulation configuration; raises planner InvalidParameter/InvalidGeometry."""
        o = self.start_offset
        return SimulationConfig(
            request=self.plan_request.to_planner(),
            gains=self.controller.to_planner(),
            filter=self.filter.to_planner(),
            noise=self.noise.to_planner(),
            replan=self.replan.to_planner(),
            step_policy=self.step_policy.to_planner(),
            gate=self.gate.to_planner(),
            steps=self.max_steps,
            start_offset=(o.lateral_m, o.along_m, math.radians(o.heading_deg)),
            band=NOISY_BAND if self.noise.measurement_noise else CLEAN_BAND,
            seed=self.seed,
        )


# --- the answer --------------------------------------------------------------------------------


class SimulationStepOut(BaseModel):
    k: int
    true_pose: PoseOut
    measured_pose: PoseOut
    estimate: EstimateOut
    reference: PoseOut
    true_error: PoseErrorOut
    command: CommandOut
    reference_index: int
    replanned: bool
    status: TrackerStatus
    true_slip_left: float
    true_slip_right: float
    measurement: MeasurementCheckOut = Field(default_factory=MeasurementCheckOut)
    faults: list[FaultOut] = Field(default_factory=list)


class SimulationMetricsOut(BaseModel):
    # read from planner.sim.simulation.SimulationMetrics
    model_config = ConfigDict(from_attributes=True)

    converged_step: int | None
    residual_lateral_m: float
    residual_along_m: float
    residual_heading_deg: float
    mean_step_m: float
    rms_lateral_m: float
    derived_area_m2: float
    replans: int
    wheel_speed_total_variation_rpm: float
    wheel_speed_max_change_rpm: float
    filter_repairs: int
    slip_error: float


class SimulationOut(BaseModel):
    """200 answer of ``POST /v1/simulations``."""

    plan: PlanOut
    steps: list[SimulationStepOut]
    metrics: SimulationMetricsOut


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
