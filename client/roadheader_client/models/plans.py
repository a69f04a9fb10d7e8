"""Wire models of a plan: the ``POST /v1/plans`` request and its answer. The roadway's models are
in ``roadheader_client.models.roadway``, the keep-out zones' in
``roadheader_client.models.keep_out``.

The defaults and bounds are the planner's (docs/model.md, "Defaults"), written out as the round
numbers they are in the wire's units; a test of the service keeps them equal to the planner's.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer

from roadheader_client.models.base import (
    INTEGRAL,
    Coord,
    PointOut,
    PoseModel,
    PoseOut,
    SlipRatio,
    WheelSpeedsOut,
    Wire,
)
from roadheader_client.models.keep_out import KeepOutList
from roadheader_client.models.roadway import CorridorOut, RoadwayModel

MAX_STEPS_CAP = 40
"""Most transition steps a plan may take (``planner.model.problem.MAX_STEPS_CAP``)."""
MAX_FOLLOW_ON_STEPS = 200
"""Most follow-on steps (``planner.model.problem.MAX_FOLLOW_ON_STEPS``)."""

VEHICLE_RANGES: dict[str, tuple[float, float]] = {
    "length_m": (1.0, 100.0),  # [m]
    "width_m": (0.5, 20.0),  # [m]
    "reference_from_front_m": (0.0, 100.0),  # [m]
    "track_gauge_m": (0.1, 20.0),  # [m]
    "wheel_radius_m": (0.01, 5.0),  # [m]
    "max_wheel_speed_rpm": (1e-4, 1e3),  # [rpm]
}
"""The wire bounds ``(lo, hi)`` of every vehicle field: the planner's physical ranges
(``planner.model.vehicle.VEHICLE_RANGES``), bounds included."""


def _vehicle_field(name: str, default: float, description: str) -> Any:
    """A vehicle field: its default (the planner's) and its wire bounds (``VEHICLE_RANGES``)."""
    lo, hi = VEHICLE_RANGES[name]
    return Field(default, allow_inf_nan=False, ge=lo, le=hi, description=description)


class VehicleModel(Wire):
    """The machine's footprint and tracks (docs/model.md, "Vehicle and kinematics")."""

    length_m: float = _vehicle_field("length_m", 10.0, "Body length, front to back [m].")
    width_m: float = _vehicle_field("width_m", 2.8, "Body width [m].")
    reference_from_front_m: float = _vehicle_field(
        "reference_from_front_m", 5.0, "Distance of the reference point P behind the front [m]."
    )
    track_gauge_m: float = _vehicle_field(
        "track_gauge_m", 2.2, "Distance between the centres of the two tracks [m]."
    )
    wheel_radius_m: float = _vehicle_field(
        "wheel_radius_m", 0.3, "Radius of the drive wheels (sprockets) [m]."
    )
    max_wheel_speed_rpm: float = _vehicle_field(
        "max_wheel_speed_rpm", 0.15, "Largest drive wheel speed [rpm], either track."
    )


class LimitsModel(Wire):
    """Per-step limits of the motion and the plan's length (docs/model.md, "Defaults")."""

    # Wire defaults are the planner's (planner.model.problem.Limits), the angles in degrees,
    # written as the round numbers they are (a test keeps them equal)
    max_step_m: Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=100.0)] = Field(
        default=0.8, description="Longest step P may drive [m/step]."
    )
    min_step_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=100.0)] = Field(
        default=0.2,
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
    max_steps: Annotated[int, Field(ge=1, le=MAX_STEPS_CAP), INTEGRAL] = Field(
        default=15, description="Most transition steps the plan may take."
    )
    step_duration_s: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=86400.0)] = Field(
        default=300.0,
        description="Duration of one step [s]: wheel speeds are the step's wheel angle over it.",
    )


class RequirementsModel(Wire):
    """What the plan must achieve besides the limits (docs/model.md, "The planning problem")."""

    head_may_cross_centre_line: bool = Field(
        default=True,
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
        default=False,
        description="One step length and turn for the whole transition (a simpler drive).",
    )
    terminal_lateral_tol_m: Annotated[float, Field(allow_inf_nan=False, ge=1e-4, le=10.0)] = Field(
        default=0.01,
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
        default=0.225, description="Left track's slip ratio, a fraction in [0, 1)."
    )
    right: SlipRatio = Field(
        default=0.225, description="Right track's slip ratio, a fraction in [0, 1)."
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
    follow_on_steps: Annotated[int, Field(ge=0, le=MAX_FOLLOW_ON_STEPS), INTEGRAL] = Field(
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
