"""Wire models of a plan: the ``POST /v1/plans`` request, its answer, and ``plan_out`` (planner
``Plan`` to ``PlanOut``: degrees for radians, GeoJSON for the shapely region and the corridor).
The roadway's models are in ``api.schemas.roadway``, the keep-out zones' in
``api.schemas.keep_out``."""

from __future__ import annotations

import hashlib
import math
from typing import Annotated, Any, Literal

import shapely
from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer

from api.schemas.base import (
    INTEGRAL,
    Coord,
    PointOut,
    PoseModel,
    PoseOut,
    SlipRatio,
    WheelSpeedsOut,
    Wire,
    pose_out,
)
from api.schemas.keep_out import KeepOutList, zones_to_planner
from api.schemas.roadway import CorridorOut, RoadwayModel, check_centre_line, corridor_out
from planner.model import problem as pp
from planner.model.plan import Plan, PlanStep
from planner.model.vehicle import VEHICLE_RANGES, Slip, Vehicle

_DEFAULT_VEHICLE = Vehicle()
_DEFAULT_LIMITS = pp.Limits()
_DEFAULT_REQ = pp.Requirements()
_DEFAULT_SLIP = Slip()


def _vehicle_range(name: str) -> Any:
    """A vehicle field's wire bounds: the planner's physical range (``VEHICLE_RANGES``)."""
    lo, hi = VEHICLE_RANGES[name]
    return Field(allow_inf_nan=False, ge=lo, le=hi)


class VehicleModel(Wire):
    length_m: Annotated[float, _vehicle_range("length_m")] = _DEFAULT_VEHICLE.length_m
    width_m: Annotated[float, _vehicle_range("width_m")] = _DEFAULT_VEHICLE.width_m
    reference_from_front_m: Annotated[float, _vehicle_range("reference_from_front_m")] = (
        _DEFAULT_VEHICLE.reference_from_front_m
    )
    track_gauge_m: Annotated[float, _vehicle_range("track_gauge_m")] = (
        _DEFAULT_VEHICLE.track_gauge_m
    )
    wheel_radius_m: Annotated[float, _vehicle_range("wheel_radius_m")] = (
        _DEFAULT_VEHICLE.wheel_radius_m
    )
    max_wheel_speed_rpm: Annotated[float, _vehicle_range("max_wheel_speed_rpm")] = (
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
    quality: Literal["fast", "best"] = Field(
        "fast",
        description=(
            "fast: the NLP's plan (tens of ms). best: that plan refined on the exact derived "
            "area (docs/model.md, 'Exact-area refinement'); never a larger derived area, 16 % "
            "smaller summed over the benchmark's starts, seconds per plan that cuts anything "
            "(the solve timeout applies). The CLI's plan and compare default to best."
        ),
    )
    keep_out: KeepOutList = Field(
        default_factory=list,
        description="Keep-out zones: ground the swept region must not touch (a hard "
        "requirement), each a named GeoJSON Polygon in the mine frame; none by default.",
    )

    @model_serializer(mode="wrap")
    def _without_empty_zones(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """No ``keep_out`` when there are none: a request serialises as it did before the
        field existed (its plan id is what it was)."""
        data: dict[str, Any] = handler(self)
        if not self.keep_out:
            data.pop("keep_out", None)
        return data

    def to_planner(self) -> pp.PlanRequest:
        """The planner's request; raises planner InvalidParameter/InvalidGeometry."""
        v, lim, q = self.vehicle, self.limits, self.requirements
        request = pp.PlanRequest(
            start=pp.Pose(self.start.x_m, self.start.y_m, math.radians(self.start.heading_deg)),
            roadway=self.roadway.to_planner(),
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
            quality=self.quality,
            keep_out=zones_to_planner(self.keep_out),
        )
        if self.roadway.centre_line is not None:
            check_centre_line(request, self.roadway.centre_line)
        return request


# --- responses ---------------------------------------------------------------------------------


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
    keep_out_clearance_m: float | None = Field(
        default=None,
        description="Least distance of the swept region to any keep-out zone [m] (0 if it "
        "touches one); null when the request has no zones.",
    )


class GeometryOut(BaseModel):
    """GeoJSON geometry in the mine frame (x east, y north, metres)."""

    type: Literal["Polygon", "MultiPolygon"]
    coordinates: list[Any]


class CandidateOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)  # read from planner.model.plan.Candidate

    steps: int
    guess: str
    status: str
    feasible: bool
    derived_area_m2: float | None
    iterations: int
    solve_time_ms: float


class SolverOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)  # read from planner.model.plan.SolverInfo

    status: str
    iterations: int
    solve_time_ms: float
    candidates: list[CandidateOut]
    refine_scores: int = Field(
        0, description="Exact scores of the exact-area refinement (0: quality fast)."
    )
    refine_time_ms: float = Field(0.0, description="Its time, part of solve_time_ms.")
    refined: bool = Field(False, description="Whether it found a strictly better plan.")


class PlanOut(BaseModel):
    """200 answer of ``POST /v1/plans``."""

    plan_id: str
    planner: str
    steps: list[StepOut]
    metrics: MetricsOut
    swept_region: GeometryOut
    solver: SolverOut
    corridor: CorridorOut | None = Field(
        default=None,
        description="The designed corridor along the plan's stretch of roadway, to draw it: "
        "the centre line, both edges and the chainage every 5 m (null only in plans stored "
        "before the field existed).",
    )


def _step_out(s: PlanStep) -> StepOut:
    return StepOut(
        index=s.index,
        section=s.section,
        v_m_per_step=s.v_m_per_step,
        turn_deg_per_step=math.degrees(s.turn_rad_per_step),
        pose=pose_out(s.pose.x_m, s.pose.y_m, s.pose.heading_rad),
        head=PointOut(x_m=s.head[0], y_m=s.head[1]),
        rear=PointOut(x_m=s.rear[0], y_m=s.rear[1]),
        wheel_speeds=WheelSpeedsOut.model_validate(s.wheel_speeds),
    )


def plan_id_for(body: PlanRequestModel, planner: str) -> str:
    """A content id: the same request to the same planner always has the same id."""
    # the default quality is left out, so that a request's id is what it was before the field
    dump = body.model_dump_json(exclude={"quality"} if body.quality == "fast" else None)
    digest = hashlib.sha256((planner + dump).encode()).hexdigest()
    return f"plan-{digest[:20]}"


def plan_out(plan: Plan, plan_id: str) -> PlanOut:
    """The wire form of a plan (converted where the units change: steps and metrics)."""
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
            keep_out_clearance_m=m.keep_out_clearance_m,
        ),
        swept_region=GeometryOut(type=geo["type"], coordinates=_lists(geo["coordinates"])),
        solver=SolverOut.model_validate(plan.solver),
        corridor=corridor_out(plan.request.roadway, plan.swept_region),
    )


def _lists(obj: Any) -> Any:
    """GeoJSON coordinates from shapely's nested tuples."""
    if isinstance(obj, tuple | list):
        return [_lists(o) for o in obj]
    return obj
