"""Headings and bearings in degrees, as the wire converts them (stdlib only).

The same conversions as ``planner.model.units`` (a test keeps them equal): the client may not
import the planner, so they are written here once more.
"""

from __future__ import annotations


def bearing_from_heading_deg(heading_deg: float) -> float:
    """The bearing [deg] of a heading [deg]: clockwise from grid north, in [0, 360).

    A heading is counter-clockwise from the mine frame's +x (east) and +y is north, so
    ``bearing = 90 - heading``, wrapped to a surveyor's [0, 360).

    >>> [bearing_from_heading_deg(h) for h in (90.0, 0.0, 135.0)]
    [0.0, 90.0, 315.0]
    """
    bearing = (90.0 - heading_deg) % 360.0
    return 0.0 if bearing == 360.0 else bearing  # -1e-17 % 360 rounds up to 360


def heading_from_bearing_deg(bearing_deg: float) -> float:
    """The heading [deg] of a bearing [deg], in (-180, 180]: the inverse of
    ``bearing_from_heading_deg`` up to whole turns.

    >>> [heading_from_bearing_deg(b) for b in (0.0, 90.0, 315.0)]
    [90.0, 0.0, 135.0]
    """
    heading = (90.0 - bearing_deg) % 360.0
    return heading - 360.0 if heading > 180.0 else heading
