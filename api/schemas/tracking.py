"""Wire models of tracking sessions and simulations, and their conversions."""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import AwareDatetime, BaseModel, BeforeValidator, Field

from api.schemas.base import (
    INTEGRAL,
    PoseModel,
    PoseOut,
    WheelSpeedsOut,
    Wire,
    degrees_at_most,
    pose_out,
    wheel_speeds_out,
)
from api.schemas.plans import PlanOut, PlanRequestModel, plan_out
from planner.control.config import FilterConfig, ReplanPolicy, StepPolicy, TrackerConfig
from planner.control.law import Command, ControllerGains
from planner.control.state import Fault, TrackerOutput
from planner.estimation.gating import GateConfig, MeasurementCheck
from planner.model.errors import InvalidGeometry, InvalidParameter, PlanInfeasible, PlannerError
from planner.model.vehicle import WheelSpeeds
from planner.sim.plant import NoiseModel
from planner.sim.simulation import CLEAN_BAND, NOISY_BAND, SimulationConfig, SimulationResult

# --- tracking sessions and simulations: requests -----------------------------------------------


_DEFAULT_GAINS = ControllerGains()
_DEFAULT_FILTER = FilterConfig()
_DEFAULT_REPLAN = ReplanPolicy()
_DEFAULT_STEP_POLICY = StepPolicy()
_DEFAULT_GATE = GateConfig()
_DEFAULT_NOISE = NoiseModel()


Gain = Annotated[float, Field(allow_inf_nan=False, ge=0.0, lt=1.0)]
Sigma = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=10.0)]
Ratio = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=0.95)]


class ControllerModel(Wire):
    """Gains of the sliding-mode tracking law, per step (planner.control.law.ControllerGains)."""

    k1_per_step: Gain = _DEFAULT_GAINS.k1
    k2_per_step: Gain = _DEFAULT_GAINS.k2
    eps1_m_per_step: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1.0)] = (
        _DEFAULT_GAINS.eps1
    )
    eps2_deg_per_step: Annotated[
        float, Field(allow_inf_nan=False, ge=0.0, le=degrees_at_most(0.1))
    ] = math.degrees(_DEFAULT_GAINS.eps2)
    delta1_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-6, le=10.0)] = _DEFAULT_GAINS.delta1
    delta2_deg: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=degrees_at_most(1.0))] = (
        math.degrees(_DEFAULT_GAINS.delta2)
    )
    k_lateral_per_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=100.0)] = (
        _DEFAULT_GAINS.k_lateral
    )

    def to_planner(self) -> ControllerGains:
        return ControllerGains(
            k1=self.k1_per_step,
            k2=self.k2_per_step,
            eps1=self.eps1_m_per_step,
            eps2=math.radians(self.eps2_deg_per_step),
            delta1=self.delta1_m,
            delta2=math.radians(self.delta2_deg),
            k_lateral=self.k_lateral_per_m,
        )


class FilterModel(Wire):
    """The state estimator and the UWB noise it assumes.

    (``planner.control.tracking.FilterConfig``)
    """

    kind: Literal["svd-ukf", "none"] = "svd-ukf"
    position_sigma_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-6, le=10.0)] = (
        _DEFAULT_FILTER.position_sigma_m
    )
    heading_sigma_deg: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=57.0)] = (
        math.degrees(_DEFAULT_FILTER.heading_sigma_rad)
    )
    slip_low: Ratio = _DEFAULT_FILTER.slip_low
    slip_high: Ratio = _DEFAULT_FILTER.slip_high
    slip_walk_std: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=0.5)] = (
        _DEFAULT_FILTER.slip_walk_std
    )
    slip_per_step_random: bool = _DEFAULT_FILTER.slip_per_step_random
    slip_prior_sigma: Annotated[float, Field(allow_inf_nan=False, ge=1e-6, le=0.5)] | None = None

    def to_planner(self) -> FilterConfig:
        return FilterConfig(
            kind=self.kind,
            position_sigma_m=self.position_sigma_m,
            heading_sigma_rad=math.radians(self.heading_sigma_deg),
            slip_low=self.slip_low,
            slip_high=self.slip_high,
            slip_walk_std=self.slip_walk_std,
            slip_per_step_random=self.slip_per_step_random,
            slip_prior_sigma=self.slip_prior_sigma,
        )


class ReplanModel(Wire):
    """When a session or simulation plans again from the estimate (``ReplanPolicy``)."""

    enabled: bool = _DEFAULT_REPLAN.enabled
    lateral_threshold_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=100.0)] = (
        _DEFAULT_REPLAN.lateral_threshold_m
    )
    heading_threshold_deg: Annotated[float, Field(allow_inf_nan=False, ge=0.01, le=180.0)] = (
        math.degrees(_DEFAULT_REPLAN.heading_threshold_rad)
    )
    along_threshold_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=1000.0)] = (
        _DEFAULT_REPLAN.along_threshold_m
    )
    max_replans: Annotated[int, Field(ge=0, le=100), INTEGRAL] = _DEFAULT_REPLAN.max_replans

    def to_planner(self) -> ReplanPolicy:
        return ReplanPolicy(
            enabled=self.enabled,
            lateral_threshold_m=self.lateral_threshold_m,
            heading_threshold_rad=math.radians(self.heading_threshold_deg),
            along_threshold_m=self.along_threshold_m,
            max_replans=self.max_replans,
        )


class StepPolicyModel(Wire):
    """Adaptive step length (``planner.control.tracking.StepPolicy``)."""

    adaptive: bool = _DEFAULT_STEP_POLICY.adaptive
    target_lateral_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=1.0)] = (
        _DEFAULT_STEP_POLICY.target_lateral_m
    )
    min_step_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=10.0)] = (
        _DEFAULT_STEP_POLICY.min_step_m
    )

    def to_planner(self) -> StepPolicy:
        return StepPolicy(self.adaptive, self.target_lateral_m, self.min_step_m)


class GateModel(Wire):
    """How each measurement is checked before it is fused.

    (``planner.estimation.gating.GateConfig``)
    """

    innovation_gate: bool = Field(
        default=_DEFAULT_GATE.innovation_gate,
        description="Gate the SVD-UKF's innovation (the physical gates always apply).",
    )
    innovation_probability: Annotated[float, Field(allow_inf_nan=False, ge=0.5, le=1.0 - 1e-12)] = (
        Field(
            default=_DEFAULT_GATE.innovation_probability,
            description="Chi-square (3 dof) probability the squared Mahalanobis distance of the "
            "innovation is checked against.",
        )
    )
    noise_sigmas: Annotated[float, Field(allow_inf_nan=False, ge=1.0, le=100.0)] = Field(
        default=_DEFAULT_GATE.noise_sigmas,
        description="Standard deviations of noise the physical gate allows beyond one step "
        "length and one turn limit.",
    )
    corridor_margin_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1000.0)] = Field(
        default=_DEFAULT_GATE.corridor_margin_m,
        description="A pose farther than this beyond the corridor's edge holds the session.",
    )
    start_radius_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=10000.0)] = Field(
        default=_DEFAULT_GATE.start_radius_m,
        description="The first pose must lie within this distance of the plan's start.",
    )
    start_heading_tolerance_deg: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=180.0)] = (
        Field(
            default=math.degrees(_DEFAULT_GATE.start_heading_tolerance_rad),
            description="... and its heading within this angle of the start heading.",
        )
    )
    max_consecutive_rejections: Annotated[int, Field(ge=1, le=1000), INTEGRAL] = Field(
        default=_DEFAULT_GATE.max_consecutive_rejections,
        description="Rejected poses in a row after which the session holds.",
    )

    def to_planner(self) -> GateConfig:
        return GateConfig(
            innovation_gate=self.innovation_gate,
            innovation_probability=self.innovation_probability,
            noise_sigmas=self.noise_sigmas,
            corridor_margin_m=self.corridor_margin_m,
            start_radius_m=self.start_radius_m,
            start_heading_tolerance_rad=min(
                math.radians(self.start_heading_tolerance_deg), math.pi
            ),
            max_consecutive_rejections=self.max_consecutive_rejections,
        )


class SessionCreateModel(Wire):
    """Body of ``POST /v1/sessions``."""

    plan_request: PlanRequestModel
    controller: ControllerModel = ControllerModel()
    filter: FilterModel = FilterModel()
    replan: ReplanModel = ReplanModel()
    step_policy: StepPolicyModel = StepPolicyModel()
    gate: GateModel = GateModel()
    horizon_steps: Annotated[int, Field(ge=1, le=1000), INTEGRAL] = 30
    """Measurements after which a session that has run through its plan has succeeded."""

    def to_planner(self) -> TrackerConfig:
        """The tracker configuration; raises planner InvalidParameter/InvalidGeometry."""
        return TrackerConfig(
            request=self.plan_request.to_planner(),
            gains=self.controller.to_planner(),
            filter=self.filter.to_planner(),
            replan=self.replan.to_planner(),
            step_policy=self.step_policy.to_planner(),
            gate=self.gate.to_planner(),
            horizon_steps=self.horizon_steps,
        )


_RFC3339 = re.compile(r"\d{4}-\d{2}-\d{2}[Tt]\d{2}:\d{2}:\d{2}(\.\d+)?([Zz]|[+-]\d{2}:\d{2})")


def _rfc3339_text(value: Any) -> Any:
    """Only an RFC 3339 date-time string (or a ``datetime``, from Python) becomes a datetime.

    The field is parsed in lax mode (a JSON string is not a ``datetime``), where pydantic would
    also take a number or a numeric string as a Unix time; the schema promises a date-time.
    """
    if isinstance(value, datetime) or (isinstance(value, str) and _RFC3339.fullmatch(value)):
        return value
    raise ValueError("must be an RFC 3339 date-time with a zone, e.g. 2026-01-02T03:04:05Z")


RFC3339 = BeforeValidator(_rfc3339_text)


class MeasurementModel(Wire):
    """Body of ``POST /v1/sessions/{id}/measurements``: one UWB pose."""

    sequence: Annotated[int, Field(ge=1, le=10**9), INTEGRAL] = Field(
        description="1 for the pose the machine starts from, then 2, 3, ... without gaps."
    )
    pose: PoseModel
    measured_at: Annotated[AwareDatetime, Field(strict=False), RFC3339] | None = Field(
        default=None, description="When the pose was measured (RFC 3339 with a zone); stored."
    )


class RelocaliseModel(Wire):
    """Body of ``POST /v1/sessions/{id}/relocalise``: a pose known to be right (a survey fix).

    It takes the session's next sequence, as a measurement would.
    """

    sequence: Annotated[int, Field(ge=1, le=10**9), INTEGRAL] = Field(
        description="The session's next sequence (measurements and relocalisations share it)."
    )
    pose: PoseModel
    measured_at: Annotated[AwareDatetime, Field(strict=False), RFC3339] | None = Field(
        default=None, description="When the pose was fixed (RFC 3339 with a zone); stored."
    )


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


def prefixed(exc: PlannerError, prefix: str) -> PlannerError:
    """``exc`` with ``prefix`` before the request fields it names (for a nested plan request).

    Field errors and the blocking requirements of an infeasible plan name paths of the plan
    request; in ``POST /v1/sessions`` and ``/v1/simulations`` that request is ``plan_request``.
    """
    if isinstance(exc, InvalidParameter | InvalidGeometry):
        return type(exc)(prefix + exc.field, exc.message)
    if isinstance(exc, PlanInfeasible):
        blocking = tuple(replace(r, requirement=prefix + r.requirement) for r in exc.blocking)
        return PlanInfeasible(exc.message, blocking)
    return exc


@contextmanager
def prefixed_errors(prefix: str) -> Iterator[None]:
    """Re-raise planner errors of the block with ``prefix`` before their field paths."""
    try:
        yield
    except PlannerError as exc:
        new = prefixed(exc, prefix)
        if new is exc:
            raise
        raise new from exc


# --- tracking sessions and simulations: responses ----------------------------------------------

SessionStatus = Literal["executing", "holding", "succeeded", "aborted", "cancelled"]
TrackerStatus = Literal["executing", "holding", "succeeded", "aborted"]


class EstimateOut(BaseModel):
    pose: PoseOut
    slip_left: float
    slip_right: float


class PoseErrorOut(BaseModel):
    """Estimated (or true) pose against the reference, in the reference's frame."""

    along_m: float = Field(description="Ahead of the schedule > 0 [m].")
    lateral_m: float = Field(description="Left of the reference > 0 [m].")
    heading_deg: float


class CommandOut(BaseModel):
    v_m_per_step: float
    turn_deg_per_step: float
    wheel_speeds: WheelSpeedsOut
    saturated: bool = Field(description="A limit cut the control law's command.")


class MeasurementCheckOut(BaseModel):
    """Whether the pose was fused, and why not."""

    accepted: bool = True
    reason: (
        Literal[
            "outside-corridor", "far-from-start", "step-length", "turn", "innovation", "holding"
        ]
        | None
    ) = Field(default=None, description="Why the pose was not fused; null when accepted.")
    innovation_mahalanobis: float | None = Field(
        default=None,
        description="Mahalanobis distance of the SVD-UKF's innovation; null without one.",
    )


class FaultOut(BaseModel):
    """Something of this step the operator should know about."""

    kind: Literal["measurement-rejected", "replan-failed", "covariance-repaired", "holding"]
    detail: str


class MeasurementOut(BaseModel):
    """200 answer of ``POST /v1/sessions/{id}/measurements`` (and ``/relocalise``)."""

    sequence: int
    estimate: EstimateOut
    pose_error: PoseErrorOut
    command: CommandOut
    reference_index: int
    reference: PoseOut | None = Field(
        default=None, description="The plan's reference pose the command tracks."
    )
    replanned: bool
    status: TrackerStatus
    plan: PlanOut | None = Field(default=None, description="The new plan when replanned.")
    measurement: MeasurementCheckOut = Field(
        default_factory=MeasurementCheckOut,
        description="Whether the pose was fused (gated first), and why not.",
    )
    faults: list[FaultOut] = Field(
        default_factory=list,
        description="Rejections, replan failures, covariance repairs and holding of this step.",
    )


class SessionCreatedOut(BaseModel):
    """201 answer of ``POST /v1/sessions``."""

    session_id: str
    plan: PlanOut
    status: SessionStatus
    next_sequence: int


class MeasurementRecordOut(BaseModel):
    sequence: int
    kind: Literal["measurement", "relocalise"] = "measurement"
    request: MeasurementModel
    response: MeasurementOut
    recorded_at: datetime


class SessionOut(BaseModel):
    """Answer of ``GET`` and ``DELETE /v1/sessions/{id}``."""

    session_id: str
    status: SessionStatus
    plan: PlanOut = Field(description="The plan being tracked (the latest, after replans).")
    next_sequence: int
    created_at: datetime
    updated_at: datetime
    history: list[MeasurementRecordOut]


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


# --- conversions of tracking outputs -----------------------------------------------------------


def command_out(command: Command, step_s: float) -> CommandOut:
    """A tracking command on the wire; wheel speeds from rad/step to rad/s over ``step_s``."""
    return CommandOut(
        v_m_per_step=command.v_m_per_step,
        turn_deg_per_step=math.degrees(command.omega_rad_per_step),
        wheel_speeds=wheel_speeds_out(
            WheelSpeeds(
                command.wheel_left_rad_per_step / step_s,
                command.wheel_right_rad_per_step / step_s,
            )
        ),
        saturated=command.saturated,
    )


def _pose(p: Any) -> PoseOut:
    return pose_out(float(p[0]), float(p[1]), float(p[2]))


def _error(e: Any) -> PoseErrorOut:
    return PoseErrorOut(along_m=float(e[0]), lateral_m=float(e[1]), heading_deg=math.degrees(e[2]))


def check_out(check: MeasurementCheck) -> MeasurementCheckOut:
    return MeasurementCheckOut(
        accepted=check.accepted,
        reason=check.reason,
        innovation_mahalanobis=check.mahalanobis,
    )


def faults_out(faults: tuple[Fault, ...]) -> list[FaultOut]:
    return [FaultOut(kind=f.kind, detail=f.detail) for f in faults]


def measurement_out(out: TrackerOutput, step_s: float, plan: PlanOut | None) -> MeasurementOut:
    """The wire answer of one tracking step (``plan``: the new plan's wire form if replanned)."""
    return MeasurementOut(
        sequence=out.sequence,
        estimate=EstimateOut(
            pose=_pose(out.estimate), slip_left=out.slip.left, slip_right=out.slip.right
        ),
        pose_error=_error(out.error),
        command=command_out(out.command, step_s),
        reference_index=out.reference_index,
        reference=_pose(out.reference),
        replanned=out.replanned,
        status=out.status,
        plan=plan,
        measurement=check_out(out.measurement),
        faults=faults_out(out.faults),
    )


def simulation_out(result: SimulationResult, plan_id: str) -> SimulationOut:
    """The wire answer of one closed-loop run."""
    step_s = result.config.request.limits.step_duration_s
    m = result.metrics
    return SimulationOut(
        plan=plan_out(result.plan, plan_id),
        steps=[
            SimulationStepOut(
                k=s.k,
                true_pose=_pose(s.true_pose),
                measured_pose=_pose(s.measured_pose),
                estimate=EstimateOut(
                    pose=_pose(s.estimate),
                    slip_left=s.output.slip.left,
                    slip_right=s.output.slip.right,
                ),
                reference=_pose(s.reference),
                true_error=_error(s.true_error),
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
        metrics=SimulationMetricsOut(
            converged_step=m.converged_step,
            residual_lateral_m=m.residual_lateral_m,
            residual_along_m=m.residual_along_m,
            residual_heading_deg=m.residual_heading_deg,
            mean_step_m=m.mean_step_m,
            rms_lateral_m=m.rms_lateral_m,
            derived_area_m2=m.derived_area_m2,
            replans=m.replans,
            wheel_speed_total_variation_rpm=m.wheel_speed_total_variation_rpm,
            wheel_speed_max_change_rpm=m.wheel_speed_max_change_rpm,
            filter_repairs=m.filter_repairs,
            slip_error=m.slip_error,
        ),
    )
