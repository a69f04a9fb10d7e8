"""Wire models of keep-out zones: named polygons in the mine frame that the cut must not touch.

A zone's ``polygon`` is a GeoJSON Polygon (RFC 7946) with its exterior ring only: the ring may be
closed (its last position repeating the first, as GeoJSON has it) or open; holes are refused (a
zone with a hole is the zones around the hole). The planner checks that the ring is a simple
polygon with a positive area (``planner.model.keep_out.KeepOutZone``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, field_validator
from pydantic_core import PydanticCustomError

from roadheader_client.models.base import Coord, Wire

MAX_ZONES = 32
"""Most keep-out zones of one request (``planner.model.keep_out.MAX_ZONES``; a test keeps them
equal)."""
MAX_ZONE_VERTICES = 256
"""Most vertices of one zone's ring (``planner.model.keep_out.MAX_ZONE_VERTICES``; likewise)."""

Position = Annotated[list[Coord], Field(min_length=2, max_length=2)]
"""``[x_m, y_m]`` in the mine frame."""
Ring = Annotated[list[Position], Field(min_length=3, max_length=MAX_ZONE_VERTICES + 1)]


class PolygonModel(Wire):
    """A GeoJSON Polygon in the mine frame (x east, y north, metres): one exterior ring."""

    type: Literal["Polygon"] = Field(description="GeoJSON geometry type.")
    coordinates: Annotated[list[Ring], Field(min_length=1, max_length=1)] = Field(
        description="[exterior ring]: the ring's [x_m, y_m] positions, closed or not; no holes."
    )

    @field_validator("coordinates", mode="before")
    @classmethod
    def _no_holes(cls, value: Any) -> Any:
        if isinstance(value, list) and len(value) > 1:
            raise PydanticCustomError(
                "polygon_holes",
                "a keep-out zone has no holes: give its exterior ring only (split a zone "
                "with a hole into zones around the hole)",
            )
        return value


class KeepOutModel(Wire):
    """Ground the cut must not touch: old workings, services, a pillar's edge."""

    name: Annotated[str, Field(min_length=1, max_length=200, pattern=r"\S")] = Field(
        description="What the zone is, as the mine names it (unique in the request; answers "
        "and diagnoses name it)."
    )
    polygon: PolygonModel = Field(description="The zone's outline (GeoJSON, mine frame).")


KeepOutList = Annotated[list[KeepOutModel], Field(max_length=MAX_ZONES)]
