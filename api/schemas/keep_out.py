"""Keep-out zones on the server: the wire models (``roadheader_client.models.keep_out``) to the
planner's ``KeepOutZone`` (which checks that a ring is a simple polygon with a positive area)."""

from __future__ import annotations

from api.schemas.roadway import indexed
from planner.model.errors import InvalidGeometry, InvalidParameter
from planner.model.keep_out import KeepOutZone
from roadheader_client.models.keep_out import KeepOutModel


def zones_to_planner(zones: list[KeepOutModel]) -> tuple[KeepOutZone, ...]:
    """The planner's zones; errors name the zone by index (``keep_out.1.polygon``)."""
    out: list[KeepOutZone] = []
    seen: dict[str, int] = {}
    for i, zone in enumerate(zones):
        if zone.name in seen:
            raise InvalidParameter(
                f"keep_out.{i}.name",
                f"zone names must be unique: {zone.name!r} is zone {seen[zone.name]}'s too",
            )
        seen[zone.name] = i
        ring = tuple((p[0], p[1]) for p in zone.polygon.coordinates[0])
        try:
            out.append(KeepOutZone(zone.name, ring))
        except (InvalidParameter, InvalidGeometry) as exc:
            raise type(exc)(indexed(exc.field, i), exc.message) from exc
    return tuple(out)
