"""Wire models of the v1 contract and their conversion to and from planner types.

JSON, SI units, the unit in every numeric field's name, angles in degrees, the mine frame of
docs/model.md. Field names are fixed by the contract (docs/api.md); fields may be added. Every
model is strict (no string-to-number coercion), rejects unknown fields, and rejects NaN and
infinities, so bad input fails here with the offending field's path.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from datetime import datetime
from typing import TYPE_CHECKING, Annotated, Any, Literal, get_args

import shapely
from pydantic import AwareDatetime, BaseModel, BeforeValidator, ConfigDict, Field, create_model

from planner import problem as pp
from planner.control import Command, ControllerGains
from planner.errors import InvalidGeometry, InvalidParameter, PlanInfeasible, PlannerError
from planner.plan import Candidate, Plan, PlanStep
from planner.plant import NoiseModel
from planner.roadway import Roadway
from planner.simulation import CLEAN_BAND, NOISY_BAND, SimulationConfig, SimulationResult
from planner.tracking import FilterConfig, ReplanPolicy, StepPolicy, TrackerConfig, TrackerOutput
from planner.vehicle import Slip, Vehicle, WheelSpeeds

# Bounded, finite numbers: absurd magnitudes are input errors, not work for the solver.
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-1e6, le=1e6)]
Angle = Annotated[float, Field(allow_inf_nan=False, ge=-3600.0, le=3600.0)]
Length = Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1000.0)]
SlipRatio = Annotated[float, Field(allow_inf_nan=False, ge=0.0, lt=1.0)]


def _integral(value: Any) -> Any:
    """A float with no fractional part as the int it is; anything else unchanged.

    JSON has one number type and JSON Schema's ``integer`` is any number without a fractional
    part, so ``2.0`` is the integer 2 under the published schema. The models are strict (no
    strings, no bools for numbers); this admits exactly the integral floats besides.
    """
    if type(value) is float and value.is_integer():
        return int(value)
    return value


INTEGRAL = BeforeValidator(_integral)
"""The last metadata of every integer field: ``Annotated[int, Field(...), INTEGRAL]`` (after
the constraints, which then stay ``minimum``/``maximum`` in the JSON schema)."""


def degrees_at_most(rad: float) -> float:
    """The largest angle [deg] that converts to at most ``rad`` (``math.radians`` rounds, and
    the planner checks its limits in radians: ``radians(degrees(0.1))`` is over 0.1)."""
    deg = math.degrees(rad)
    while math.radians(deg) > rad:
        deg = math.nextafter(deg, -math.inf)
    return deg


_DEFAULT_VEHICLE = Vehicle()
_DEFAULT_ROADWAY = Roadway()
_DEFAULT_LIMITS = pp.Limits()
_DEFAULT_REQ = pp.Requirements()
_DEFAULT_SLIP = Slip()


class Wire(BaseModel):
    """Base of every wire model: strict, closed, no NaN."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class PoseModel(Wire):
    """A pose of the reference point P in the mine frame."""

    x_m: Coord
    y_m: Coord
    heading_deg: Angle = Field(description="From +X (east), counter-clockwise [deg].")


class PointModel(Wire):
    x_m: Coord
    y_m: Coord


class RoadwayModel(Wire):
    point: PointModel = PointModel(x_m=_DEFAULT_ROADWAY.point_x_m, y_m=_DEFAULT_ROADWAY.point_y_m)
    heading_deg: Angle = math.degrees(_DEFAULT_ROADWAY.heading_rad)
    width_m: Length = _DEFAULT_ROADWAY.width_m


class VehicleModel(Wire):
    length_m: Length = _DEFAULT_VEHICLE.length_m
    width_m: Length = _DEFAULT_VEHICLE.width_m
    reference_from_front_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1000.0)] = (
        _DEFAULT_VEHICLE.reference_from_front_m
    )
    track_gauge_m: Length = _DEFAULT_VEHICLE.track_gauge_m
    wheel_radius_m: Length = _DEFAULT_VEHICLE.wheel_radius_m
    max_wheel_speed_rpm: Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1e4)] = (
        _DEFAULT_VEHICLE.max_wheel_speed_rpm
    )


class LimitsModel(Wire):
    max_step_m: Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=100.0)] = (
        _DEFAULT_LIMITS.max_step_m
    )
    min_step_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=100.0)] = (
        _DEFAULT_LIMITS.min_step_m
    )
    max_turn_deg_per_step: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=45.0)] = (
        math.degrees(_DEFAULT_LIMITS.max_turn_rad_per_step)
    )
    max_turn_change_deg_per_step: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=90.0)] = (
        math.degrees(_DEFAULT_LIMITS.max_turn_change_rad_per_step)
    )
    max_steps: Annotated[int, Field(ge=1, le=pp.MAX_STEPS_CAP), INTEGRAL] = (
        _DEFAULT_LIMITS.max_steps
    )
    step_duration_s: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=86400.0)] = (
        _DEFAULT_LIMITS.step_duration_s
    )


class RequirementsModel(Wire):
    head_may_cross_centre_line: bool = _DEFAULT_REQ.head_may_cross_centre_line
    final_along_min_m: Coord | None = None
    final_along_max_m: Coord | None = None
    constant_controls: bool = _DEFAULT_REQ.constant_controls
    terminal_lateral_tol_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=10.0)] = (
        _DEFAULT_REQ.terminal_lateral_tol_m
    )
    terminal_heading_tol_deg: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=28.0)] = (
        math.degrees(_DEFAULT_REQ.terminal_heading_tol_rad)
    )


class SlipModel(Wire):
    left: SlipRatio = _DEFAULT_SLIP.left
    right: SlipRatio = _DEFAULT_SLIP.right


class PlanRequestModel(Wire):
    """Body of ``POST /v1/plans``; everything but ``start`` defaults to docs/model.md."""

    start: PoseModel
    roadway: RoadwayModel = RoadwayModel()
    vehicle: VehicleModel = VehicleModel()
    limits: LimitsModel = LimitsModel()
    requirements: RequirementsModel = RequirementsModel()
    slip: SlipModel = SlipModel()
    follow_on_steps: Annotated[int, Field(ge=0, le=pp.MAX_FOLLOW_ON_STEPS), INTEGRAL] = 5

    def to_planner(self) -> pp.PlanRequest:
        """The planner's request; raises planner InvalidParameter/InvalidGeometry."""
        r, v, lim, q = self.roadway, self.vehicle, self.limits, self.requirements
        return pp.PlanRequest(
            start=pp.Pose(self.start.x_m, self.start.y_m, math.radians(self.start.heading_deg)),
            roadway=Roadway(r.point.x_m, r.point.y_m, math.radians(r.heading_deg), r.width_m),
            vehicle=Vehicle(
                v.length_m,
                v.width_m,
                v.reference_from_front_m,
                v.track_gauge_m,
                v.wheel_radius_m,
                v.max_wheel_speed_rpm,
            ),
            limits=pp.Limits(
                max_step_m=lim.max_step_m,
                min_step_m=lim.min_step_m,
                max_turn_rad_per_step=math.radians(lim.max_turn_deg_per_step),
                max_turn_change_rad_per_step=math.radians(lim.max_turn_change_deg_per_step),
                max_steps=lim.max_steps,
                step_duration_s=lim.step_duration_s,
            ),
            requirements=pp.Requirements(
                head_may_cross_centre_line=q.head_may_cross_centre_line,
                final_along_min_m=q.final_along_min_m,
                final_along_max_m=q.final_along_max_m,
                constant_controls=q.constant_controls,
                terminal_lateral_tol_m=q.terminal_lateral_tol_m,
                terminal_heading_tol_rad=math.radians(q.terminal_heading_tol_deg),
            ),
            slip=Slip(self.slip.left, self.slip.right),
            follow_on_steps=self.follow_on_steps,
        )


# --- responses ---------------------------------------------------------------------------------


class PointOut(BaseModel):
    x_m: float
    y_m: float


class PoseOut(BaseModel):
    x_m: float
    y_m: float
    heading_deg: float


class WheelSpeedsOut(BaseModel):
    left_rad_s: float
    right_rad_s: float
    left_rpm: float
    right_rpm: float


class StepOut(BaseModel):
    index: int
    section: Literal["transition", "follow_on"]
    v_m_per_step: float
    turn_deg_per_step: float
    pose: PoseOut = Field(description="Pose of P after the step (mine frame).")
    head: PointOut
    rear: PointOut
    wheel_speeds: WheelSpeedsOut


class MetricsOut(BaseModel):
    transition_steps: int
    swept_area_m2: float
    derived_area_m2: float
    overcut_left_m2: float
    overcut_right_m2: float
    max_step_m: float
    final_lateral_error_m: float
    final_heading_error_deg: float
    head_crossed_centre_line: bool


class GeometryOut(BaseModel):
    """GeoJSON geometry in the mine frame (x east, y north, metres)."""

    type: Literal["Polygon", "MultiPolygon"]
    coordinates: list[Any]


class CandidateOut(BaseModel):
    steps: int
    guess: str
    status: str
    feasible: bool
    derived_area_m2: float | None
    iterations: int
    solve_time_ms: float


class SolverOut(BaseModel):
    status: str
    iterations: int
    solve_time_ms: float
    candidates: list[CandidateOut]


class PlanOut(BaseModel):
    """200 answer of ``POST /v1/plans``."""

    plan_id: str
    planner: str
    steps: list[StepOut]
    metrics: MetricsOut
    swept_region: GeometryOut
    solver: SolverOut


def wheel_speeds_out(w: WheelSpeeds) -> WheelSpeedsOut:
    return WheelSpeedsOut(
        left_rad_s=w.left_rad_s,
        right_rad_s=w.right_rad_s,
        left_rpm=w.left_rpm,
        right_rpm=w.right_rpm,
    )


def pose_out(x_m: float, y_m: float, heading_rad: float) -> PoseOut:
    return PoseOut(x_m=x_m, y_m=y_m, heading_deg=math.degrees(heading_rad))


def _step_out(s: PlanStep) -> StepOut:
    return StepOut(
        index=s.index,
        section=s.section,
        v_m_per_step=s.v_m_per_step,
        turn_deg_per_step=math.degrees(s.turn_rad_per_step),
        pose=pose_out(s.pose.x_m, s.pose.y_m, s.pose.heading_rad),
        head=PointOut(x_m=s.head[0], y_m=s.head[1]),
        rear=PointOut(x_m=s.rear[0], y_m=s.rear[1]),
        wheel_speeds=wheel_speeds_out(s.wheel_speeds),
    )


def _candidate_out(c: Candidate) -> CandidateOut:
    return CandidateOut(
        steps=c.steps,
        guess=c.guess,
        status=c.status,
        feasible=c.feasible,
        derived_area_m2=c.derived_area_m2,
        iterations=c.iterations,
        solve_time_ms=c.solve_time_ms,
    )


def plan_id_for(body: PlanRequestModel, planner: str) -> str:
    """A content id: the same request to the same planner always has the same id."""
    digest = hashlib.sha256((planner + body.model_dump_json()).encode()).hexdigest()
    return f"plan-{digest[:20]}"


def plan_out(plan: Plan, plan_id: str) -> PlanOut:
    """The wire form of a plan."""
    m = plan.metrics
    geo = shapely.geometry.mapping(plan.swept_region)
    return PlanOut(
        plan_id=plan_id,
        planner=plan.planner,
        steps=[_step_out(s) for s in plan.steps],
        metrics=MetricsOut(
            transition_steps=m.transition_steps,
            swept_area_m2=m.swept_area_m2,
            derived_area_m2=m.derived_area_m2,
            overcut_left_m2=m.overcut_left_m2,
            overcut_right_m2=m.overcut_right_m2,
            max_step_m=m.max_step_m,
            final_lateral_error_m=m.final_lateral_error_m,
            final_heading_error_deg=math.degrees(m.final_heading_error_rad),
            head_crossed_centre_line=m.head_crossed_centre_line,
        ),
        swept_region=GeometryOut(type=geo["type"], coordinates=_lists(geo["coordinates"])),
        solver=SolverOut(
            status=plan.solver.status,
            iterations=plan.solver.iterations,
            solve_time_ms=plan.solver.solve_time_ms,
            candidates=[_candidate_out(c) for c in plan.solver.candidates],
        ),
    )


def _lists(obj: Any) -> Any:
    """GeoJSON coordinates from shapely's nested tuples."""
    if isinstance(obj, tuple | list):
        return [_lists(o) for o in obj]
    return obj


# --- tracking sessions and simulations: requests -----------------------------------------------

PlannerName = Literal["optimal", "arc", "pure_pursuit"]
"""Every planner a request may name (``planning.PLANNER_NAMES``; a test keeps them equal)."""

_DEFAULT_GAINS = ControllerGains()
_DEFAULT_FILTER = FilterConfig()
_DEFAULT_REPLAN = ReplanPolicy()
_DEFAULT_STEP_POLICY = StepPolicy()
_DEFAULT_NOISE = NoiseModel()


Gain = Annotated[float, Field(allow_inf_nan=False, ge=0.0, lt=1.0)]
Sigma = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=10.0)]
Ratio = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=0.95)]


class ControllerModel(Wire):
    """Gains of the sliding-mode tracking law (``planner.control.ControllerGains``), per step."""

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
    """The state estimator and the UWB noise it assumes (``planner.tracking.FilterConfig``)."""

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
    """Adaptive step length (``planner.tracking.StepPolicy``)."""

    adaptive: bool = _DEFAULT_STEP_POLICY.adaptive
    target_lateral_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=1.0)] = (
        _DEFAULT_STEP_POLICY.target_lateral_m
    )
    min_step_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=10.0)] = (
        _DEFAULT_STEP_POLICY.min_step_m
    )

    def to_planner(self) -> StepPolicy:
        return StepPolicy(self.adaptive, self.target_lateral_m, self.min_step_m)


class SessionCreateModel(Wire):
    """Body of ``POST /v1/sessions``."""

    plan_request: PlanRequestModel
    controller: ControllerModel = ControllerModel()
    filter: FilterModel = FilterModel()
    replan: ReplanModel = ReplanModel()
    step_policy: StepPolicyModel = StepPolicyModel()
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


# --- compare: partial plan requests ------------------------------------------------------------


def _patch_model(model: type[BaseModel]) -> type[BaseModel]:
    """``model`` with every field optional (nested wire models patched too), for overrides."""
    fields: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        ann: Any = info.annotation
        if isinstance(ann, type) and issubclass(ann, Wire):
            ann = _patch_model(ann)
        if info.metadata:
            ann = Annotated[ann, *info.metadata]
        fields[name] = (ann | None, None)
    return create_model(f"{model.__name__}Patch", __base__=Wire, **fields)


if TYPE_CHECKING:  # mypy sees the full models; at run time every field of a patch is optional
    PosePatch = PoseModel
    RoadwayPatch = RoadwayModel
    VehiclePatch = VehicleModel
    LimitsPatch = LimitsModel
    RequirementsPatch = RequirementsModel
    SlipPatch = SlipModel
else:
    PosePatch = _patch_model(PoseModel)
    RoadwayPatch = _patch_model(RoadwayModel)
    VehiclePatch = _patch_model(VehicleModel)
    LimitsPatch = _patch_model(LimitsModel)
    RequirementsPatch = _patch_model(RequirementsModel)
    SlipPatch = _patch_model(SlipModel)


class VariantModel(Wire):
    """One row of a comparison: a planner and the parts of the base request it overrides."""

    name: Annotated[str, Field(min_length=1, max_length=64)]
    planner: PlannerName = "optimal"
    start: PosePatch | None = None
    roadway: RoadwayPatch | None = None
    vehicle: VehiclePatch | None = None
    limits: LimitsPatch | None = None
    requirements: RequirementsPatch | None = None
    slip: SlipPatch | None = None
    follow_on_steps: Annotated[int, Field(ge=0, le=pp.MAX_FOLLOW_ON_STEPS), INTEGRAL] | None = None

    def overrides(self) -> dict[str, Any]:
        """The fields this variant sets, as nested dicts (what it merges onto the base).

        A null overrides nothing where the plan request cannot hold a null (``"limits": null``
        or ``"limits": {"max_steps": null}`` keep the base's limits); where it can
        (``requirements.final_along_min_m``) the null is the override.
        """
        data = self.model_dump(exclude_unset=True, exclude={"name", "planner"})
        return _without_nulls(data, PlanRequestModel)


def _nullable(annotation: Any) -> bool:
    return annotation is None or type(None) in get_args(annotation)


def _without_nulls(data: dict[str, Any], model: type[BaseModel]) -> dict[str, Any]:
    """``data`` less the nulls of fields of ``model`` that cannot be null (nested too)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        annotation = model.model_fields[key].annotation
        if value is None and not _nullable(annotation):
            continue
        if (
            isinstance(value, dict)
            and isinstance(annotation, type)
            and issubclass(annotation, BaseModel)
        ):
            value = _without_nulls(value, annotation)
        out[key] = value
    return out


MAX_VARIANTS = 8
"""Most variants one ``POST /v1/plans/compare`` may ask for."""


class CompareRequestModel(Wire):
    """Body of ``POST /v1/plans/compare``."""

    base: PlanRequestModel
    variants: Annotated[list[VariantModel], Field(min_length=1, max_length=MAX_VARIANTS)]


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``override`` deep-merged onto ``base`` (dicts merge key by key, anything else replaces).

    >>> merge({"limits": {"max_steps": 15, "max_step_m": 0.8}}, {"limits": {"max_steps": 20}})
    {'limits': {'max_steps': 20, 'max_step_m': 0.8}}
    """
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


# --- tracking sessions and simulations: responses ----------------------------------------------

SessionStatus = Literal["executing", "succeeded", "aborted", "cancelled"]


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


class MeasurementOut(BaseModel):
    """200 answer of ``POST /v1/sessions/{id}/measurements``."""

    sequence: int
    estimate: EstimateOut
    pose_error: PoseErrorOut
    command: CommandOut
    reference_index: int
    reference: PoseOut | None = Field(
        default=None, description="The plan's reference pose the command tracks."
    )
    replanned: bool
    status: Literal["executing", "succeeded", "aborted"]
    plan: PlanOut | None = Field(default=None, description="The new plan when replanned.")


class SessionCreatedOut(BaseModel):
    """201 answer of ``POST /v1/sessions``."""

    session_id: str
    plan: PlanOut
    status: SessionStatus
    next_sequence: int


class MeasurementRecordOut(BaseModel):
    sequence: int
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


class CompareRowOut(BaseModel):
    name: str
    planner: PlannerName
    metrics: MetricsOut | None
    plan: PlanOut | None
    error: ProblemOut | None = Field(
        default=None, description="Why this variant has no plan (plan-infeasible, solver-failed)."
    )


class CompareOut(BaseModel):
    """200 answer of ``POST /v1/plans/compare``: one row per variant, in order."""

    rows: list[CompareRowOut]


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
    status: Literal["executing", "succeeded", "aborted"]
    true_slip_left: float
    true_slip_right: float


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


# --- problems, health ---------------------------------------------------------------------------


class FieldErrorOut(BaseModel):
    field: str = Field(description="Dotted path of the offending field, e.g. limits.max_step_m.")
    message: str
    type: str = Field(description="Machine-readable error kind, e.g. greater_than.")


class RelaxationOut(BaseModel):
    requirement: str = Field(description="Request field path of the blocking requirement.")
    current: float | bool | None
    feasible_from: float | bool | None
    unit: str
    message: str
    alone: bool


class ProblemOut(BaseModel):
    """An RFC 9457 problem (``application/problem+json``)."""

    type: str
    title: str
    status: int
    detail: str
    instance: str | None = None
    request_id: str | None = None
    errors: list[FieldErrorOut] | None = None
    blocking: list[RelaxationOut] | None = None
    expected: int | None = Field(default=None, description="409: the session's next sequence.")
    got: int | None = Field(default=None, description="409: the sequence that was sent.")


class LivezOut(BaseModel):
    status: Literal["alive"]


class ReadyzOut(BaseModel):
    status: Literal["ready", "not_ready"]
    store: bool
    workers_ready: int
    workers_total: int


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
