"""Plans on the server: the wire models (``roadheader_client.models.plans``) to the planner's
``PlanRequest``, and ``plan_out`` (planner ``Plan`` to ``PlanOut``: degrees for radians, GeoJSON
for the shapely region and the corridor)."""

from __future__ import annotations

import hashlib
import math
from typing import Any

import shapely

from api.schemas.base import pose_out
from api.schemas.keep_out import zones_to_planner
from api.schemas.roadway import check_centre_line, corridor_out, roadway_to_planner
from planner.model import problem as pp
from planner.model.plan import Plan, PlanStep
from planner.model.vehicle import Slip, Vehicle
from roadheader_client.models.base import PointOut, WheelSpeedsOut
from roadheader_client.models.plans import (
    GeometryOut,
    MetricsOut,
    PlanOut,
    PlanRequestModel,
    SolverOut,
    StepOut,
)


def plan_request_to_planner(body: PlanRequestModel) -> pp.PlanRequest:
    """The planner's request; raises planner InvalidParameter/InvalidGeometry."""
    v, lim, q = body.vehicle, body.limits, body.requirements
    request = pp.PlanRequest(
        start=pp.Pose(body.start.x_m, body.start.y_m, body.start.heading_rad),
        roadway=roadway_to_planner(body.roadway),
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
        slip=Slip(body.slip.left, body.slip.right),
        follow_on_steps=body.follow_on_steps,
        quality=body.quality,
        keep_out=zones_to_planner(body.keep_out),
    )
    if body.roadway.centre_line is not None:
        check_centre_line(request, body.roadway.centre_line)
    return request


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
