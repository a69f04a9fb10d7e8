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


def _vehicle_field(name: str, description: str) -> Any:
    """A vehicle field: the planner's default and its wire bounds, the planner's physical range
    (``VEHICLE_RANGES``)."""
    lo, hi = VEHICLE_RANGES[name]
    return Field(
        getattr(_DEFAULT_VEHICLE, name), allow_inf_nan=False, ge=lo, le=hi, description=description
    )


class VehicleModel(Wire):
    """The machine's footprint and tracks (docs/model.md, "Vehicle and kinematics")."""

    length_m: float = _vehicle_field("length_m", "Body length, front to back [m].")
    width_m: float = _vehicle_field("width_m", "Body width [m].")
    reference_from_front_m: float = _vehicle_field(
        "reference_from_front_m", "Distance of the reference point P behind the front [m]."
    )
    track_gauge_m: float = _vehicle_field(
        "track_gauge_m", "Distance between the centres of the two tracks [m]."
    )
    wheel_radius_m: float = _vehicle_field(
        "wheel_radius_m", "Radius of the drive wheels (sprockets) [m]."
    )
    max_wheel_speed_rpm: float = _vehicle_field(
        "max_wheel_speed_rpm", "Largest drive wheel speed [rpm], either track."
    )


class LimitsModel(Wire):
    """Per-step limits of the motion and the plan's length (docs/model.md, "Defaults")."""

    # Wire defaults are the planner's in degrees, written as the round numbers they are (a test
    # keeps them equal to pp.Limits()'s)
    max_step_m: Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=100.0)] = Field(
        default=_DEFAULT_LIMITS.max_step_m, description="Longest step P may drive [m/step]."
    )
    min_step_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=100.0)] = Field(
        default=_DEFAULT_LIMITS.min_step_m,
        description="Shortest step of the transition [m/step] (at most max_step_m).",
    )
    max_turn_deg_per_step: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=45.0)] = Field(
        default=3.0, description="Largest heading change over one step [deg/step]."
    )
    max_turn_change_deg_per_step: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=90.0)] = (
        Field(
            default=1.5,
            description="Largest change of the turn from one step to the next [deg/step].",
        )
    )
    max_steps: Annotated[int, Field(ge=1, le=pp.MAX_STEPS_CAP), INTEGRAL] = Field(
        default=_DEFAULT_LIMITS.max_steps, description="Most transition steps the plan may take."
    )
    step_duration_s: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=86400.0)] = Field(
        default=_DEFAULT_LIMITS.step_duration_s,
        description="Duration of one step [s]: wheel speeds are the step's wheel angle over it.",
    )


class RequirementsModel(Wire):
    """What the plan must achieve besides the limits (docs/model.md, "The planning problem")."""

    head_may_cross_centre_line: bool = Field(
        default=_DEFAULT_REQ.head_may_cross_centre_line,
        description="Whether the cutting head may swing past the centre line on the way.",
    )
    final_along_min_m: Coord | None = Field(
        default=None,
        description="Least chainage of P at the end of the transition [m]; null: free.",
    )
    final_along_max_m: Coord | None = Field(
        default=None,
        description="Largest chainage of P at the end of the transition [m]; null: free.",
    )
    constant_controls: bool = Field(
        default=_DEFAULT_REQ.constant_controls,
        description="One step length and turn for the whole transition (a simpler drive).",
    )
    terminal_lateral_tol_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=10.0)] = Field(
        default=_DEFAULT_REQ.terminal_lateral_tol_m,
        description="Largest offset of P from the centre line at the end of the transition [m].",
    )
    terminal_heading_tol_deg: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=28.0)] = (
        Field(
            default=0.2,
            description="Largest heading error against the line at the end of the transition "
            "[deg].",
        )
    )


class SlipModel(Wire):
    """Nominal track slip the plan assumes (docs/model.md, "Vehicle and kinematics")."""

    left: SlipRatio = Field(
        default=_DEFAULT_SLIP.left, description="Left track's slip ratio, a fraction in [0, 1)."
    )
    right: SlipRatio = Field(
        default=_DEFAULT_SLIP.right, description="Right track's slip ratio, a fraction in [0, 1)."
    )


class PlanRequestModel(Wire):
    """Body of ``POST /v1/plans``; everything but ``start`` defaults to docs/model.md."""

    start: PoseModel = Field(description="Where the machine is: the pose of P to plan from.")
    roadway: RoadwayModel = Field(
        default=RoadwayModel(),
        description="The designed roadway: straight (default) or with bends.",
    )
    vehicle: VehicleModel = Field(default=VehicleModel(), description="The machine.")
    limits: LimitsModel = Field(default=LimitsModel(), description="Per-step limits of the motion.")
    requirements: RequirementsModel = Field(
        default=RequirementsModel(), description="What the plan must achieve."
    )
    slip: SlipModel = Field(default=SlipModel(), description="Nominal track slip.")
    follow_on_steps: Annotated[int, Field(ge=0, le=pp.MAX_FOLLOW_ON_STEPS), INTEGRAL] = Field(
        default=5, description="Full steps along the line after the transition, part of the plan."
    )
    quality: Literal["fast", "best"] = Field(
        default="fast",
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
            start=pp.Pose(self.start.x_m, self.start.y_m, self.start.heading_rad),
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
    """One step of a plan: its controls and where the machine is after it."""

    index: int = Field(description="The step's number, from 1.")
    section: Literal["transition", "follow_on"] = Field(
        description="transition: onto the line; follow_on: full steps along it afterwards."
    )
    v_m_per_step: float = Field(description="Step length of P [m/step].")
    turn_deg_per_step: float = Field(
        description="Heading change over the step [deg/step], left (counter-clockwise) > 0."
    )
    pose: PoseOut = Field(description="Pose of P after the step (mine frame).")
    head: PointOut = Field(description="Front centre point of the body after the step.")
    rear: PointOut = Field(description="Back centre point of the body after the step.")
    wheel_speeds: WheelSpeedsOut = Field(
        description="Drive wheel speeds of the step (at the request's nominal slip)."
    )


class MetricsOut(BaseModel):
    """What the plan costs and how well it ends (docs/model.md, "Excavation area")."""

    transition_steps: int = Field(description="Steps of the transition (follow-on excluded).")
    swept_area_m2: float = Field(description="Ground the footprint covers over the plan [m2].")
    derived_area_m2: float = Field(
        description="Swept ground outside the corridor and the start footprint [m2]: the "
        "objective, rock cut beyond the design."
    )
    overcut_left_m2: float = Field(description="Part of derived_area_m2 left of the line [m2].")
    overcut_right_m2: float = Field(description="Part of derived_area_m2 right of the line [m2].")
    max_step_m: float = Field(description="Longest step of the plan [m].")
    final_lateral_error_m: float = Field(
        description="Offset of P from the centre line at the end of the transition [m]."
    )
    final_heading_error_deg: float = Field(
        description="Heading error against the line at the end of the transition [deg]."
    )
    head_crossed_centre_line: bool = Field(
        description="Whether the cutting head swung past the centre line."
    )
    keep_out_clearance_m: float | None = Field(
        default=None,
        description="Least distance of the swept region to any keep-out zone [m] (0 if it "
        "touches one); null when the request has no zones.",
    )


class GeometryOut(BaseModel):
    """GeoJSON geometry in the mine frame (x east, y north, metres)."""

    type: Literal["Polygon", "MultiPolygon"] = Field(description="GeoJSON geometry type.")
    coordinates: list[Any] = Field(
        description="GeoJSON coordinates: rings of [x_m, y_m] positions (a list of them for a "
        "MultiPolygon)."
    )


class CandidateOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)  # read from planner.model.plan.Candidate

    steps: int = Field(description="Transition steps of this solve.")
    guess: str = Field(description="Where the solve started from (arc, elastic, warm, ...).")
    status: str = Field(description="IPOPT's return status, e.g. Solve_Succeeded.")
    feasible: bool = Field(description="Whether the result met every limit and requirement.")
    derived_area_m2: float | None = Field(
        description="The result's derived area [m2]; null when it is not a verified plan."
    )
    iterations: int = Field(description="IPOPT iterations of this solve.")
    solve_time_ms: float = Field(description="Time of this solve [ms].")


class SolverOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)  # read from planner.model.plan.SolverInfo

    status: str = Field(
        description="IPOPT's status of the chosen solve (heuristic for a baseline planner)."
    )
    iterations: int = Field(description="IPOPT iterations of all solves together.")
    solve_time_ms: float = Field(description="The planner's own time for the request [ms].")
    candidates: list[CandidateOut] = Field(description="Every NLP solve made, in order.")
    refine_scores: int = Field(
        default=0, description="Exact scores of the exact-area refinement (0: quality fast)."
    )
    refine_time_ms: float = Field(default=0.0, description="Its time, part of solve_time_ms.")
    refined: bool = Field(default=False, description="Whether it found a strictly better plan.")


class PlanOut(BaseModel):
    """200 answer of ``POST /v1/plans``."""

    plan_id: str = Field(
        description="Content id: the same request to the same planner has the same id."
    )
    planner: str = Field(description="The planner that made it: optimal, arc or pure_pursuit.")
    steps: list[StepOut] = Field(description="The transition steps, then the follow-on steps.")
    metrics: MetricsOut = Field(description="Areas and terminal errors of the plan.")
    swept_region: GeometryOut = Field(
        description="Ground the footprint covers over the whole plan (GeoJSON, mine frame)."
    )
    solver: SolverOut = Field(description="How the planner found it.")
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
