"""Wire models of the roadway: the straight form (a point and a heading) or a designed centre line
of straights and arcs, the rules between a centre line and the rest of a plan request, and the
corridor geometry a plan answer carries so that a client can draw it (docs/api.md, "Roadways
with bends").

A roadway is either form, never both: ``{"point", "heading_deg", "width_m"}`` (the v1 form, the
line x = 2 m along +y by default) or ``{"centre_line", "width_m"}``, whose start point and first
heading are the roadway's. A centre line of straights only is the straight roadway it describes
(the planner's straight frame, bit for bit).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
import shapely
from pydantic import BaseModel, Field, SerializerFunctionWrapHandler, model_serializer

from api.schemas.base import Angle, Length, PointModel, PointOut, Wire
from planner.model import problem as pp
from planner.model.centre_line import MAX_ELEMENTS, ArcElement, CentreLine, LineElement
from planner.model.errors import InvalidGeometry, InvalidParameter
from planner.model.roadway import Roadway
from planner.model.units import FloatArray

_DEFAULT_ROADWAY = Roadway()

ElementLength = Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1e4)]
Radius = Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1e5)]

ELEMENT_KINDS = ("line", "arc")
"""The tags of the element union; pydantic puts the tag into an error's location
(``elements.2.arc.radius_m``), and ``api.problems.field_path`` takes it out again."""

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


class LineElementModel(Wire):
    """A straight (a tangent) of the centre line."""

    kind: Literal["line"] = Field(description="A straight element.")
    length_m: ElementLength = Field(description="Length along the line [m].")


class ArcElementModel(Wire):
    """A circular curve of the centre line, turning less than a full circle."""

    kind: Literal["arc"] = Field(description="A circular arc element.")
    length_m: ElementLength = Field(
        description="Length along the centre line [m]; a curve of deflection Delta [rad] on "
        "radius R is R Delta long."
    )
    radius_m: Radius = Field(
        description="Radius of the centre line [m]: at least limits.max_step_m / "
        "limits.max_turn_deg_per_step (in rad), the tightest curve the machine can follow at "
        "full steps."
    )
    direction: Literal["left", "right"] = Field(
        description="Which way it turns, seen in the direction of travel."
    )


ElementModel = Annotated[LineElementModel | ArcElementModel, Field(discriminator="kind")]


class CentreLineModel(Wire):
    """A designed centre line as a mine plan's setting-out sheet lists it (docs/model.md)."""

    start: PointModel = Field(description="Start of the chainage (s = 0), mine frame.")
    heading_deg: Angle = Field(
        description="Heading of the first tangent at the start, from +X (east), "
        "counter-clockwise [deg]."
    )
    elements: Annotated[list[ElementModel], Field(min_length=1, max_length=MAX_ELEMENTS)] = Field(
        description="Straights and arcs in order of chainage, each starting with the heading "
        "the one before ends with. Behind the start and past the end the line continues "
        "straight; the elements must reach past the plan (see docs/api.md)."
    )

    def to_planner(self) -> CentreLine:
        """The planner's centre line; its errors name the element by index."""
        elements: list[LineElement | ArcElement] = []
        for i, e in enumerate(self.elements):
            try:
                if isinstance(e, ArcElementModel):
                    elements.append(ArcElement(e.length_m, e.radius_m, e.direction))
                else:
                    elements.append(LineElement(e.length_m))
            except (InvalidParameter, InvalidGeometry) as exc:
                raise type(exc)(indexed(exc.field, i), exc.message) from exc
        return CentreLine(
            self.start.x_m, self.start.y_m, math.radians(self.heading_deg), tuple(elements)
        )


def indexed(field: str, index: int) -> str:
    """A planner field path with its first unknown list index (``[]``) filled in, the edge's way.

    >>> indexed("roadway.centre_line.elements[].radius_m", 2)
    'roadway.centre_line.elements.2.radius_m'
    """
    return field.replace("[]", f".{index}", 1)


class RoadwayModel(Wire):
    """The designed roadway: a straight line through ``point`` at ``heading_deg`` (the v1 form),
    or a ``centre_line`` of straights and arcs; never both."""

    point: PointModel = Field(
        default=PointModel(x_m=_DEFAULT_ROADWAY.point_x_m, y_m=_DEFAULT_ROADWAY.point_y_m),
        description="A point of a straight roadway's centre line (s = 0 there). Not with "
        "centre_line.",
    )
    heading_deg: Angle = Field(
        default=math.degrees(_DEFAULT_ROADWAY.heading_rad),
        description="Direction of a straight roadway, from +X (east), counter-clockwise [deg]. "
        "Not with centre_line.",
    )
    width_m: Length = Field(
        default=_DEFAULT_ROADWAY.width_m,
        description="Width of the designed corridor, wall to wall [m].",
    )
    centre_line: CentreLineModel | None = Field(
        default=None,
        description="A roadway with bends: its centre line (then point and heading_deg are "
        "not given: the centre line's start and heading are the roadway's).",
    )

    @model_serializer(mode="wrap")
    def _one_form(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """Either form, as it was given: a stored request reads back as the same roadway, and
        the straight form serialises as it did before ``centre_line`` existed (plan ids)."""
        data: dict[str, Any] = handler(self)
        if self.centre_line is None:
            data.pop("centre_line", None)
        else:
            data.pop("point", None)
            data.pop("heading_deg", None)
        return data

    def to_planner(self) -> Roadway:
        """The planner's roadway; raises InvalidParameter/InvalidGeometry naming the field."""
        if self.centre_line is None:
            return Roadway(
                self.point.x_m, self.point.y_m, math.radians(self.heading_deg), self.width_m
            )
        given = sorted(self.model_fields_set & {"point", "heading_deg"})
        if given:
            raise InvalidParameter(
                f"roadway.{given[0]}",
                "must not be given with roadway.centre_line: a roadway with bends starts at "
                "centre_line.start with centre_line.heading_deg",
            )
        line = self.centre_line.to_planner()
        if all(isinstance(e, LineElement) for e in line.elements):
            # straights only: the straight roadway, so that it plans as the v1 form does
            return Roadway(line.start_x_m, line.start_y_m, line.heading_rad, self.width_m)
        return Roadway.from_centre_line(line, self.width_m)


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


class LineStringOut(BaseModel):
    """A GeoJSON LineString in the mine frame (x east, y north, metres)."""

    type: Literal["LineString"] = Field(description="GeoJSON geometry type.")
    coordinates: list[list[float]] = Field(description="The line's [x_m, y_m] positions.")


class ChainageTickOut(BaseModel):
    chainage_m: float = Field(description="Chainage s of the tick [m], a multiple of 5 m.")
    point: PointOut = Field(description="The centre line's point there (mine frame).")
    heading_deg: float = Field(description="The centre line's tangent there [deg].")


class CorridorOut(BaseModel):
    """The designed corridor along the plan's stretch of roadway, to draw it (mine frame)."""

    chainage_from_m: float = Field(description="Chainage where the lines below start [m].")
    chainage_to_m: float = Field(description="Chainage where they end [m].")
    centre_line: LineStringOut = Field(description="The centre line (d = 0).")
    left_edge: LineStringOut = Field(description="The corridor's edge at d = +width_m / 2.")
    right_edge: LineStringOut = Field(description="The corridor's edge at d = -width_m / 2.")
    chainage_ticks: list[ChainageTickOut] = Field(
        description="The centre line's points every 5 m of chainage from chainage_from_m."
    )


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
