"""The shared model: request types, the plan, the vehicle and roadway, errors, units.

Everything the other roles exchange is defined here, and this package imports none of them.
"""

from planner.model.centre_line import ArcElement, CentreLine, Element, LineElement
from planner.model.errors import (
    FilterDiverged,
    InvalidGeometry,
    InvalidParameter,
    PlanInfeasible,
    PlannerError,
    Relaxation,
    SolverFailed,
)
from planner.model.keep_out import KeepOutZone
from planner.model.plan import AreaMetrics, Candidate, Plan, PlanMetrics, PlanStep, SolverInfo
from planner.model.problem import Limits, PlanRequest, Pose, Requirements
from planner.model.roadway import Roadway
from planner.model.units import FloatArray, wrap_angle
from planner.model.vehicle import Slip, Vehicle, WheelSpeeds

__all__ = [
    "ArcElement",
    "AreaMetrics",
    "Candidate",
    "CentreLine",
    "Element",
    "FilterDiverged",
    "FloatArray",
    "InvalidGeometry",
    "InvalidParameter",
    "KeepOutZone",
    "Limits",
    "LineElement",
    "Plan",
    "PlanInfeasible",
    "PlanMetrics",
    "PlanRequest",
    "PlanStep",
    "PlannerError",
    "Pose",
    "Relaxation",
    "Requirements",
    "Roadway",
    "Slip",
    "SolverFailed",
    "SolverInfo",
    "Vehicle",
    "WheelSpeeds",
    "wrap_angle",
]
