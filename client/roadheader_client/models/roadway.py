"""Wire models of the roadway: the straight form (a point and a heading) or a designed centre line
of straights and arcs, and the corridor geometry a plan answer carries so that a client can draw
it (docs/api.md, "Roadways with bends"). The rules between a centre line and the rest of a plan
request (an arc the machine can follow, a start near the line, a line long enough) are the
service's, which answers a request that breaks one with a 422 naming the field.

A roadway is either form, never both: ``{"point", "heading_deg", "width_m"}`` (the v1 form, the
line x = 2 m along +y by default) or ``{"centre_line", "width_m"}``, whose start point and first
heading are the roadway's.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, SerializerFunctionWrapHandler, model_serializer

from roadheader_client.models.base import Angle, Length, PointModel, PointOut, Wire

MAX_ELEMENTS = 64
"""Most elements of a centre line (``planner.model.centre_line.MAX_ELEMENTS``; a test keeps them
equal)."""

ElementLength = Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1e4)]
Radius = Annotated[float, Field(allow_inf_nan=False, gt=0.0, le=1e5)]

ELEMENT_KINDS = ("line", "arc")
"""The tags of the element union; pydantic puts the tag into an error's location
(``elements.2.arc.radius_m``), and ``api.problems.field_path`` takes it out again."""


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


class RoadwayModel(Wire):
    """The designed roadway: a straight line through ``point`` at ``heading_deg`` (the v1 form),
    or a ``centre_line`` of straights and arcs; never both."""

    point: PointModel = Field(
        default=PointModel(x_m=2.0, y_m=0.0),
        description="A point of a straight roadway's centre line (s = 0 there). Not with "
        "centre_line.",
    )
    heading_deg: Angle = Field(
        default=90.0,
        description="Direction of a straight roadway, from +X (east), counter-clockwise [deg]. "
        "Not with centre_line.",
    )
    width_m: Length = Field(
        default=5.0,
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
