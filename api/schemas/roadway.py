"""The roadway on the server: the wire models (``roadheader_client.models.roadway``, the straight
form or a centre line of straights and arcs) to the planner's ``Roadway``, the rules between a
centre line and the rest of a plan request, and the corridor geometry a plan answer carries so
that a client can draw it (docs/api.md, "Roadways with bends").

A centre line of straights only is the straight roadway it describes (the planner's straight
frame, bit for bit).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely

from planner.model import problem as pp
from planner.model.centre_line import ArcElement, CentreLine, LineElement
from planner.model.errors import InvalidGeometry, InvalidParameter
from planner.model.roadway import Roadway
from planner.model.units import FloatArray
from roadheader_client.models.base import PointOut
from roadheader_client.models.roadway import (
    ArcElementModel,
    CentreLineModel,
    ChainageTickOut,
    CorridorOut,
    LineStringOut,
    RoadwayModel,
)

START_LATERAL_MARGIN_SHARE = 1.0
"""On a roadway with bends the start may be at most ``width_m / 2`` plus this share of
``width_m / 2`` from the centre line (the corridor and half its width again on either side)."""

CHAINAGE_TICK_M = 5.0
"""Spacing of the chainage ticks of a plan answer's corridor [m]."""
CORRIDOR_MARGIN_M = 5.0
"""How far the answer's corridor reaches past the swept region at either end [m], rounded out to
whole ticks."""
DRAW_CHORD_TOL_M = 1e-3
"""Largest sagitta of the chords of the answer's curved corridor edges [m]: far below what a
drawing resolves, at about 2 vertices per metre of a 30 m arc (the scoring uses
``roadway.CHORD_TOL_M``)."""


def centre_line_to_planner(line: CentreLineModel) -> CentreLine:
    """The planner's centre line; its errors name the element by index."""
    elements: list[LineElement | ArcElement] = []
    for i, e in enumerate(line.elements):
        try:
            if isinstance(e, ArcElementModel):
                elements.append(ArcElement(e.length_m, e.radius_m, e.direction))
            else:
                elements.append(LineElement(e.length_m))
        except (InvalidParameter, InvalidGeometry) as exc:
            raise type(exc)(indexed(exc.field, i), exc.message) from exc
    return CentreLine(
        line.start.x_m, line.start.y_m, math.radians(line.heading_deg), tuple(elements)
    )


def indexed(field: str, index: int) -> str:
    """A planner field path with its first unknown list index (``[]``) filled in, the edge's way.

    >>> indexed("roadway.centre_line.elements[].radius_m", 2)
    'roadway.centre_line.elements.2.radius_m'
    """
    return field.replace("[]", f".{index}", 1)


def roadway_to_planner(roadway: RoadwayModel) -> Roadway:
    """The planner's roadway; raises InvalidParameter/InvalidGeometry naming the field."""
    if roadway.centre_line is None:
        return Roadway(
            roadway.point.x_m, roadway.point.y_m, math.radians(roadway.heading_deg), roadway.width_m
        )
    given = sorted(roadway.model_fields_set & {"point", "heading_deg"})
    if given:
        raise InvalidParameter(
            f"roadway.{given[0]}",
            "must not be given with roadway.centre_line: a roadway with bends starts at "
            "centre_line.start with centre_line.heading_deg",
        )
    line = centre_line_to_planner(roadway.centre_line)
    if all(isinstance(e, LineElement) for e in line.elements):
        # straights only: the straight roadway, so that it plans as the v1 form does
        return Roadway(line.start_x_m, line.start_y_m, line.heading_rad, roadway.width_m)
    return Roadway.from_centre_line(line, roadway.width_m)


def check_centre_line(request: pp.PlanRequest, line: CentreLineModel) -> None:
    """The rules between a centre line and the rest of a plan request (docs/api.md).

    Raises InvalidParameter or InvalidGeometry naming the field: an arc tighter than the machine
    can follow at full steps, a start outside the corridor plus half its width or more than a
    machine length behind the line's start, a line that ends before the plan's reach.
    """
    lim, road = request.limits, request.roadway
    tightest_m = lim.max_step_m / lim.max_turn_rad_per_step
    for i, e in enumerate(line.elements):
        if isinstance(e, ArcElementModel) and e.radius_m < tightest_m:
            raise InvalidParameter(
                f"roadway.centre_line.elements.{i}.radius_m",
                f"must be at least {tightest_m:.3f} m, got {e.radius_m:g} m: the turn limit "
                f"(limits.max_turn_deg_per_step {math.degrees(lim.max_turn_rad_per_step):g} "
                f"deg) at full steps (limits.max_step_m {lim.max_step_m:g} m) cannot follow a "
                "tighter curve; raise the turn limit or shorten the steps",
            )
    s0, d0 = (float(c) for c in road.to_road(request.start.as_tuple()[:2]))
    reach_d = road.half_width_m * (1.0 + START_LATERAL_MARGIN_SHARE)
    if abs(d0) > reach_d:
        raise InvalidGeometry(
            "start",
            f"the start is {abs(d0):.2f} m from the centre line (at chainage {s0:.2f} m); on a "
            f"roadway with bends it must be within the corridor plus half its width "
            f"(|d| <= {reach_d:g} m)",
        )
    behind_m = request.vehicle.length_m
    if s0 < -behind_m:
        raise InvalidGeometry(
            "start",
            f"the start is at chainage {s0:.2f} m, more than a machine length ({behind_m:g} m) "
            "behind the centre line's start: start the centre line behind the machine",
        )
    steps = lim.max_steps + request.follow_on_steps
    need_m = s0 + steps * lim.max_step_m
    end_m = sum(e.length_m for e in line.elements)
    if end_m < need_m:
        raise InvalidGeometry(
            "roadway.centre_line.elements",
            f"the centre line ends at chainage {end_m:g} m, short of the plan's reach "
            f"{need_m:.2f} m (the start's chainage {s0:.2f} m plus (limits.max_steps "
            f"{lim.max_steps} + follow_on_steps {request.follow_on_steps}) x limits.max_step_m "
            f"{lim.max_step_m:g} m): extend the last element or add one",
        )


# --- the answer's corridor ---------------------------------------------------------------------


def offset_line(
    roadway: Roadway, s_lo: float, s_hi: float, d: float, chord_tol_m: float = DRAW_CHORD_TOL_M
) -> FloatArray:
    """Points (K, 2) [m] of the line at offset ``d`` [m] from ``s_lo`` to ``s_hi`` [m] (mine
    frame): its two ends on a straight roadway, ``CentreLine.offset_polyline`` with bends.

    >>> (offset_line(Roadway(), 0.0, 10.0, 2.5).round(9) + 0.0).tolist()  # the default's left edge
    [[-0.5, 0.0], [-0.5, 10.0]]
    """
    if roadway.centre_line is None:
        return roadway.to_mine(np.array([[s_lo, d], [s_hi, d]]))
    return roadway.centre_line.offset_polyline(s_lo, s_hi, d, chord_tol_m)


def _line_string(points: FloatArray) -> LineStringOut:
    return LineStringOut(type="LineString", coordinates=points.tolist())


def corridor_out(roadway: Roadway, region: Any) -> CorridorOut:
    """The corridor around ``region`` (the swept region, mine frame): from ``CORRIDOR_MARGIN_M``
    before its least chainage to as far past its greatest, rounded out to whole ticks."""
    s = roadway.to_road(shapely.get_coordinates(region))[:, 0]
    lo = CHAINAGE_TICK_M * math.floor((float(s.min()) - CORRIDOR_MARGIN_M) / CHAINAGE_TICK_M)
    hi = CHAINAGE_TICK_M * math.ceil((float(s.max()) + CORRIDOR_MARGIN_M) / CHAINAGE_TICK_M)
    ticks = lo + CHAINAGE_TICK_M * np.arange(round((hi - lo) / CHAINAGE_TICK_M) + 1)
    poses = roadway.pose_to_mine(np.stack([ticks, np.zeros_like(ticks), np.zeros_like(ticks)], -1))
    hw = roadway.half_width_m
    return CorridorOut(
        chainage_from_m=lo,
        chainage_to_m=hi,
        centre_line=_line_string(offset_line(roadway, lo, hi, 0.0)),
        left_edge=_line_string(offset_line(roadway, lo, hi, hw)),
        right_edge=_line_string(offset_line(roadway, lo, hi, -hw)),
        chainage_ticks=[
            ChainageTickOut(
                chainage_m=float(s_m),
                point=PointOut(x_m=float(p[0]), y_m=float(p[1])),
                heading_deg=math.degrees(float(p[2])),
            )
            for s_m, p in zip(ticks, poses, strict=True)
        ],
    )
