"""Standard scenarios shared by the tests (like shapely's tests/common.py)."""

from __future__ import annotations

import math

from planner.problem import Limits, PlanRequest, Pose, Requirements
from planner.roadway import Roadway
from planner.vehicle import Slip, Vehicle

VEHICLE = Vehicle()
ROADWAY = Roadway()
NO_SLIP = Slip(0.0, 0.0)

WORKED_EXAMPLE_START = Pose(0.8, 0.0, math.radians(95.0))
"""The worked example of docs/model.md: 1.2 m left of the line x = 2, heading 5 deg away."""


def request(
    x_m: float = 0.8,
    y_m: float = 0.0,
    heading_deg: float = 95.0,
    *,
    roadway: Roadway = ROADWAY,
    limits: Limits | None = None,
    requirements: Requirements | None = None,
    follow_on_steps: int = 5,
) -> PlanRequest:
    """A plan request with the defaults of docs/model.md and the given start."""
    return PlanRequest(
        start=Pose(x_m, y_m, math.radians(heading_deg)),
        roadway=roadway,
        limits=limits or Limits(),
        requirements=requirements or Requirements(),
        follow_on_steps=follow_on_steps,
    )


def request_in_road_frame(
    s_m: float, d_m: float, heading_rel_deg: float, roadway: Roadway = ROADWAY, **kwargs: object
) -> PlanRequest:
    """A plan request whose start is given relative to the roadway: (s, d, heading offset)."""
    x, y, th = roadway.pose_to_mine([s_m, d_m, math.radians(heading_rel_deg)])
    return request(float(x), float(y), math.degrees(float(th)), roadway=roadway, **kwargs)  # type: ignore[arg-type]
