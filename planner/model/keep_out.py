"""Keep-out zones: ground the cut must not touch (old workings, services, a pillar's edge).

A zone is a simple polygon in the mine frame; a plan's swept region must not intersect any
zone of its request (a hard requirement, verified exactly with shapely like every other one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import shapely

from planner.model.errors import InvalidGeometry, InvalidParameter

MAX_ZONES = 32
"""Most keep-out zones one request may have."""
MAX_ZONE_VERTICES = 256
"""Most vertices one zone's ring may have."""


@dataclass(frozen=True)
class KeepOutZone:
    """A named polygon in the mine frame that the swept region must not intersect.

    Examples
    --------
    >>> zone = KeepOutZone("old working", ((5.0, 2.0), (7.0, 2.0), (7.0, 6.0), (5.0, 6.0)))
    >>> zone.polygon.area
    8.0
    """

    name: str
    """What the zone is, as the mine names it (shown in answers and diagnoses)."""
    ring: tuple[tuple[float, float], ...]
    """The polygon's exterior ring, mine-frame ``(x [m], y [m])`` vertices, 3 to
    ``MAX_ZONE_VERTICES`` of them (closing the ring by repeating the first is optional)."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip() or len(self.name) > 200:
            raise InvalidParameter(
                "keep_out[].name", f"must be 1 to 200 characters, got {self.name!r}"
            )
        ring = tuple((float(x), float(y)) for x, y in self.ring)
        if len(ring) > 1 and ring[0] == ring[-1]:
            ring = ring[:-1]
        if not 3 <= len(ring) <= MAX_ZONE_VERTICES:
            raise InvalidParameter(
                "keep_out[].polygon",
                f"must have 3 to {MAX_ZONE_VERTICES} distinct vertices, got {len(ring)}",
            )
        if not all(math.isfinite(c) for xy in ring for c in xy):
            raise InvalidParameter("keep_out[].polygon", "vertices must be finite numbers")
        object.__setattr__(self, "ring", ring)
        poly = shapely.Polygon(ring)
        if not poly.is_valid or poly.area <= 0.0:
            raise InvalidGeometry(
                "keep_out[].polygon",
                f"zone {self.name!r} must be a simple polygon with a positive area "
                f"({shapely.is_valid_reason(poly)})",
            )

    @cached_property
    def polygon(self) -> shapely.Polygon:
        """The zone as a shapely polygon (mine frame)."""
        return shapely.Polygon(self.ring)
