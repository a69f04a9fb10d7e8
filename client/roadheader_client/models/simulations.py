"""Wire models of ``POST /v1/simulations``: one seeded closed-loop run against the simulated
machine (its noise, the true start's offset), and the answer with every step and the run's
metrics."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from roadheader_client.models.base import INTEGRAL, PoseOut, Wire
from roadheader_client.models.plans import PlanOut, PlanRequestModel
from roadheader_client.models.tracker import (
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
)

# --- the request -------------------------------------------------------------------------------


class NoiseModelIn(Wire):
    """Process (slip) and measurement (UWB) noise of the simulated machine (``NoiseModel``)."""

    slip_mode: Literal["random", "bias", "nominal"] = Field(
        default="random",
        description="random: each track's slip drawn every step; bias: drawn once per run and "
        "held; nominal: nominal_slip throughout.",
    )
    slip_low: Ratio = Field(default=0.1, description="Lower end of the uniform slip distribution.")
    slip_high: Ratio = Field(
        default=0.35, description="Upper end of the uniform slip distribution."
    )
    nominal_slip: Ratio = Field(
        default=0.225,
        description="Slip of both tracks when slip_mode is nominal.",
    )
    measurement_noise: bool = Field(default=True, description="Whether the UWB pose is noisy.")
    position_sigma_m: Sigma = Field(
        default=0.03,
        description="Standard deviation of the UWB position, x and y each [m].",
    )
    heading_sigma_deg: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=57.0)] = Field(
        default=1.5, description="Standard deviation of the UWB heading [deg]."
    )


class StartOffsetModel(Wire):
    """True start minus planned start, in the planned start's frame."""

    lateral_m: Annotated[float, Field(allow_inf_nan=False, ge=-10.0, le=10.0)] = Field(
        default=0.0, description="To the left of the planned start's direction > 0 [m]."
    )
    along_m: Annotated[float, Field(allow_inf_nan=False, ge=-10.0, le=10.0)] = Field(
        default=0.0, description="Ahead of the planned start > 0 [m]."
    )
    heading_deg: Annotated[float, Field(allow_inf_nan=False, ge=-30.0, le=30.0)] = Field(
        default=0.0,
        description="Heading offset, counter-clockwise > 0 [deg] (relative, not a bearing).",
    )


MAX_SIMULATION_STEPS = 200
"""Longest closed-loop run ``POST /v1/simulations`` accepts [steps]."""


class SimulationRequestModel(Wire):
    """Body of ``POST /v1/simulations``: one seeded closed-loop run."""

    plan_request: PlanRequestModel = Field(description="The plan to drive (as POST /v1/plans).")
    controller: ControllerModel = Field(default=ControllerModel(), description="The tracking law.")
    filter: FilterModel = Field(default=FilterModel(), description="The state estimator.")
    noise: NoiseModelIn = Field(
        default=NoiseModelIn(), description="The simulated machine's noise."
    )
    replan: ReplanModel = Field(default=ReplanModel(), description="When to plan again.")
    step_policy: StepPolicyModel = Field(
        default=StepPolicyModel(), description="Adaptive step length."
    )
    gate: GateModel = Field(default=GateModel(), description="Checks of each measurement.")
    start_offset: StartOffsetModel = Field(
        default=StartOffsetModel(),
        description="Where the machine truly starts, from the planned start.",
    )
    seed: Annotated[int, Field(ge=0, le=2**32 - 1), INTEGRAL] = Field(
        default=0, description="Seed of the noise: the same request gives the same run."
    )
    max_steps: Annotated[int, Field(ge=1, le=MAX_SIMULATION_STEPS), INTEGRAL] = Field(
        default=30, description="Steps to run [steps]."
    )


# --- the answer --------------------------------------------------------------------------------


class SimulationStepOut(BaseModel):
    """One step of the run: what the machine did and what the tracker saw and commanded."""

    k: int = Field(description="The step's number, from 1.")
    true_pose: PoseOut = Field(description="The simulated machine's true pose.")
    measured_pose: PoseOut = Field(description="The (noisy) UWB pose the tracker got.")
    estimate: EstimateOut = Field(description="The filter's estimate after fusing it.")
    reference: PoseOut = Field(description="The plan's reference pose the command tracks.")
    true_error: PoseErrorOut = Field(description="The true pose against the reference.")
    command: CommandOut = Field(description="The command sent to the machine.")
    reference_index: int = Field(description="Index of the reference step in the plan.")
    replanned: bool = Field(description="Whether the tracker planned again on this step.")
    status: TrackerStatus = Field(description="The tracker's status after the step.")
    true_slip_left: float = Field(description="The left track's true slip over the step.")
    true_slip_right: float = Field(description="The right track's true slip over the step.")
    measurement: MeasurementCheckOut = Field(
        default_factory=MeasurementCheckOut, description="Whether the pose was fused."
    )
    faults: list[FaultOut] = Field(default_factory=list, description="This step's faults.")


class SimulationMetricsOut(BaseModel):
    # read from planner.sim.simulation.SimulationMetrics
    model_config = ConfigDict(from_attributes=True)

    converged_step: int | None = Field(
        description="First step from which the true errors stay in the convergence band; null "
        "if they never do (docs/tracking.md)."
    )
    residual_lateral_m: float = Field(
        description="Mean |offset| from the centre line over the last steps [m]."
    )
    residual_along_m: float = Field(
        description="Mean |along-track error| against the reference over the last steps [m]."
    )
    residual_heading_deg: float = Field(
        description="Mean |heading error| against the line over the last steps [deg]."
    )
    mean_step_m: float = Field(description="Mean true step length [m].")
    rms_lateral_m: float = Field(description="RMS lateral error against the reference [m].")
    derived_area_m2: float = Field(description="Derived area of the driven path [m2].")
    replans: int = Field(description="Times the tracker planned again.")
    wheel_speed_total_variation_rpm: float = Field(
        description="Sum of the wheel speed changes between steps, both tracks [rpm]."
    )
    wheel_speed_max_change_rpm: float = Field(
        description="Largest wheel speed change between two steps [rpm]."
    )
    filter_repairs: int = Field(description="Covariance repairs of the filter.")
    slip_error: float = Field(
        description="|estimated - true mean slip| at the end, worst track (0 without a filter)."
    )


class SimulationOut(BaseModel):
    """200 answer of ``POST /v1/simulations``."""

    plan: PlanOut = Field(description="The plan the run starts from.")
    steps: list[SimulationStepOut] = Field(description="Every step of the run, in order.")
    metrics: SimulationMetricsOut = Field(description="The run's scores (true quantities).")
