"""Standard scenarios shared by the tests (like shapely's tests/common.py)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from planner.control.state import TrackerState
from planner.model.problem import Limits, PlanRequest, Pose, Requirements
from planner.model.roadway import Roadway
from planner.model.vehicle import Slip, Vehicle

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


# --- standard start poses for planner comparisons (mine frame, default roadway x = 2) ----------

OFF_LINE_STARTS: tuple[tuple[float, float, float], ...] = (
    (0.8, 0.0, 95.0),  # the worked example: 1.2 m left, 5 deg away from the line
    (0.6, 0.0, 93.0),  # 1.4 m left, 3 deg away
    (3.3, 0.0, 86.0),  # 1.3 m right, 4 deg away
    (3.2, 0.0, 85.0),  # the worked example mirrored about the line
    (3.4, 0.0, 87.0),  # (0.6, 93) mirrored
    (0.7, 0.0, 94.0),  # (3.3, 86) mirrored
)
"""Starts ``(x_m, y_m, heading_deg)`` whose start footprint already sticks out of the corridor
(a front corner beyond |d| = 2.5 m), heading away from the line."""

ON_LINE_STARTS: tuple[tuple[float, float, float], ...] = (
    (1.7, 0.0, 91.0),  # 0.3 m left, 1 deg away
    (2.3, 0.0, 89.0),  # 0.3 m right, 1 deg away
    (2.5, 5.0, 92.0),  # 0.5 m right, 2 deg toward the line
)
"""Starts near the line whose footprint lies inside the corridor: no overcut is needed."""


def request_with_slip(base: PlanRequest, left: float, right: float) -> PlanRequest:
    """``base`` with the nominal slip replaced by ``Slip(left, right)``."""
    from dataclasses import replace

    return replace(base, slip=Slip(left, right))


def request_with_vehicle(base: PlanRequest, **vehicle_fields: float) -> PlanRequest:
    """``base`` with some fields of its vehicle replaced (e.g. ``max_wheel_speed_rpm``)."""
    from dataclasses import replace

    return replace(base, vehicle=replace(base.vehicle, **vehicle_fields))


PLAN_STEP_KEYS = frozenset(
    {
        "index",
        "section",
        "v_m_per_step",
        "turn_deg_per_step",
        "pose",
        "head",
        "rear",
        "wheel_speeds",
    }
)
"""Fields of a step of the ``POST /v1/plans`` answer, fixed by the contract (issue 4)."""
PLAN_METRIC_KEYS = frozenset(
    {
        "transition_steps",
        "swept_area_m2",
        "derived_area_m2",
        "overcut_left_m2",
        "overcut_right_m2",
        "max_step_m",
        "final_lateral_error_m",
        "final_heading_error_deg",
        "head_crossed_centre_line",
    }
)
"""Fields of the plan's metrics, fixed by the contract."""


def offset(pose: np.ndarray, along: float = 0.0, lateral: float = 0.0, heading: float = 0.0):
    """``pose`` moved in its own frame (lateral > 0: to the left)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array(
        [pose[0] + along * c - lateral * s, pose[1] + along * s + lateral * c, pose[2] + heading]
    )


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def json_round_trip(state: TrackerState) -> TrackerState:
    """What the HTTP service's persistence does: asdict -> JSON text -> TrackerState."""
    text = json.dumps(dataclasses.asdict(state))
    raw = json.loads(text)
    return TrackerState(**{name: _tuples(value) for name, value in raw.items()})
