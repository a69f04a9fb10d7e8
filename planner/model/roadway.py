"""The designed roadway: a centre line, straight or with bends, and its corridor.

The roadway frame has ``s`` along the centre line (the chainage, from the line's point, in the
line's direction) and ``d`` the signed lateral offset, left of the direction positive. Headings
in the roadway frame are relative to the centre line's tangent at ``s`` and wrapped to
(-pi, pi].

A straight roadway is a point and a heading (``centre_line=None``), with the closed-form frame
below. A roadway with bends has a ``CentreLine`` of straights and arcs (planner/model/
centre_line.py) starting at that point and heading; it continues straight behind its start and
past its end. Its corridor and bands are polygons whose curved edges are chords within
``CHORD_TOL_M`` of the exact offset arcs (docs/model.md, "Roadways with bends").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike

from planner.model._checks import finite, positive
from planner.model.centre_line import CentreLine
from planner.model.errors import InvalidGeometry, InvalidParameter
from planner.model.units import FloatArray, wrap_angle

CHORD_TOL_M = 1e-4
"""Largest sagitta of the chords that stand for an arc in the corridor and band polygons [m].

Each chord's circular segment is less than the chord times this, and the chords of a band's outer
edge lose area while those of its inner edge add some, so a band's area is exact to within
``CHORD_TOL_M`` times its longer curved edge: for the corridor of width w along an arc of radius R
and angle theta, ``|area - theta R w| <= CHORD_TOL_M (R + w/2) theta``, 3.3e-3 m^2 for 30 m of arc
at R = 30 m, w = 5 m. Measured there: -3.4e-4 m^2, close to -(2/3) CHORD_TOL_M w theta (the outer
edge, which loses area, is the longer by w theta). That is far below the swept region's sampling
error (about 0.01 m^2, planner/planning/geometry.py), at about 6.5 vertices per metre of arc of
radius 30 m on each edge."""


@dataclass(frozen=True)
class Roadway:
    """A designed roadway (defaults: the straight line x = 2 m along +Y, 5 m wide).

    ``point_x_m``, ``point_y_m`` and ``heading_rad`` are the start of chainage and the first
    tangent's heading, for a straight roadway and one with bends alike; build the latter with
    ``Roadway.from_centre_line``.
    """

    point_x_m: float = 2.0
    """Mine-frame x of a point on the centre line (the centre line's start, if it has one)."""
    point_y_m: float = 0.0
    """Mine-frame y of that point; s = 0 there."""
    heading_rad: float = math.pi / 2
    """Direction of the centre line at s = 0, from +X counter-clockwise [rad]. On a roadway with
    bends the tangent turns: ``tangent_heading_at(s)`` is the heading at chainage s."""
    width_m: float = 5.0
    """Designed width; the corridor is |d| <= width_m / 2."""
    centre_line: CentreLine | None = None
    """The centre line's straights and arcs, starting at the point and heading above; ``None``
    for a straight roadway. Its half width must stay below its smallest radius."""

    def __post_init__(self) -> None:
        finite("roadway.point.x_m", self.point_x_m)
        finite("roadway.point.y_m", self.point_y_m)
        finite("roadway.heading_deg", self.heading_rad)
        positive("roadway.width_m", self.width_m)
        line = self.centre_line
        if line is None:
            return
        if not isinstance(line, CentreLine):
            raise InvalidParameter(
                "roadway.centre_line", f"must be a CentreLine or None, got {type(line).__name__}"
            )
        if (line.start_x_m, line.start_y_m, line.heading_rad) != (
            self.point_x_m,
            self.point_y_m,
            self.heading_rad,
        ):
            raise InvalidParameter(
                "roadway.centre_line.start",
                f"must be the roadway's point and heading ({self.point_x_m!r}, "
                f"{self.point_y_m!r}, {self.heading_rad!r} rad), got ({line.start_x_m!r}, "
                f"{line.start_y_m!r}, {line.heading_rad!r} rad); use Roadway.from_centre_line",
            )
        if self.width_m / 2.0 >= line.min_radius_m:
            raise InvalidParameter(
                "roadway.width_m",
                f"half the width must be below the smallest radius of the centre line, "
                f"{line.min_radius_m:g} m, got {self.width_m!r}",
            )

    @classmethod
    def from_centre_line(cls, centre_line: CentreLine, width_m: float = 5.0) -> Roadway:
        """The roadway along ``centre_line``, ``width_m`` [m] wide.

        >>> from planner.model.centre_line import ArcElement, LineElement
        >>> elements = (LineElement(20.0), ArcElement(15.0, 30.0, "right"))
        >>> line = CentreLine(2.0, 0.0, math.pi / 2, elements)
        >>> road = Roadway.from_centre_line(line)
        >>> road.to_road([0.8, 3.0]).round(6).tolist()  # on the first tangent: as the default
        [3.0, 1.2]
        """
        return cls(
            centre_line.start_x_m,
            centre_line.start_y_m,
            centre_line.heading_rad,
            width_m,
            centre_line=centre_line,
        )

    @property
    def has_bends(self) -> bool:
        """Whether the centre line has an arc: a centre line of straights only is a straight
        line (its elements continue one another), planned as the straight roadway."""
        line = self.centre_line
        return line is not None and math.isfinite(line.min_radius_m)

    @property
    def half_width_m(self) -> float:
        return self.width_m / 2.0

    def _straight_only(self, name: str) -> None:
        if self.centre_line is not None:
            raise InvalidGeometry(
                "roadway.centre_line",
                f"Roadway.{name} is defined for a straight roadway only; on one with bends use "
                "tangent_heading_at(s)",
            )

    @property
    def direction(self) -> FloatArray:
        """Unit vector along the line (a straight roadway only: raises InvalidGeometry with
        bends, whose direction depends on s; see ``tangent_heading_at``)."""
        self._straight_only("direction")
        return np.array([math.cos(self.heading_rad), math.sin(self.heading_rad)])

    @property
    def normal(self) -> FloatArray:
        """Unit vector to the left of the line (a straight roadway only, as ``direction``)."""
        self._straight_only("normal")
        return np.array([-math.sin(self.heading_rad), math.cos(self.heading_rad)])

    def to_road(self, points: ArrayLike) -> FloatArray:
        """Mine-frame points (..., 2) to roadway coordinates (..., 2) = (s, d).

        With bends: the closest point of the centre line (``CentreLine.to_road``).

        >>> Roadway().to_road([0.8, 3.0]).round(6).tolist()
        [3.0, 1.2]
        """
        if self.centre_line is not None:
            return self.centre_line.to_road(points)
        rel = np.asarray(points, dtype=float) - np.array([self.point_x_m, self.point_y_m])
        return np.stack([rel @ self.direction, rel @ self.normal], axis=-1)

    def to_mine(self, road: ArrayLike) -> FloatArray:
        """Roadway coordinates (..., 2) = (s, d) to mine-frame points (..., 2)."""
        if self.centre_line is not None:
            return self.centre_line.to_mine(road)
        sd = np.asarray(road, dtype=float)
        origin = np.array([self.point_x_m, self.point_y_m])
        return origin + sd[..., :1] * self.direction + sd[..., 1:2] * self.normal

    def pose_to_road(self, poses: ArrayLike) -> FloatArray:
        """Mine-frame poses (..., 3) to roadway poses (s, d, heading relative to the tangent)."""
        if self.centre_line is not None:
            return self.centre_line.pose_to_road(poses)
        p = np.asarray(poses, dtype=float)
        sd = self.to_road(p[..., :2])
        return np.concatenate([sd, wrap_angle(p[..., 2:3] - self.heading_rad)], axis=-1)

    def pose_to_mine(self, road_poses: ArrayLike) -> FloatArray:
        """Roadway poses (..., 3) to mine-frame poses (..., 3)."""
        if self.centre_line is not None:
            return self.centre_line.pose_to_mine(road_poses)
        q = np.asarray(road_poses, dtype=float)
        xy = self.to_mine(q[..., :2])
        return np.concatenate([xy, wrap_angle(q[..., 2:3] + self.heading_rad)], axis=-1)

    def tangent_heading_at(self, s: ArrayLike) -> FloatArray:
        """Heading of the centre line's tangent at chainages ``s`` (...,) [rad], not wrapped.

        >>> Roadway().tangent_heading_at([0.0, 50.0]).round(6).tolist()
        [1.570796, 1.570796]
        """
        s_arr = np.asarray(s, dtype=float)
        if self.centre_line is not None:
            return self.centre_line.pose_at(s_arr)[..., 2]
        return np.full(s_arr.shape, self.heading_rad)

    def curvature_at(self, s: ArrayLike) -> FloatArray:
        """Signed curvature of the centre line at chainages ``s`` (...,) [1/m], left positive."""
        s_arr = np.asarray(s, dtype=float)
        if self.centre_line is not None:
            return self.centre_line.curvature_at(s_arr)
        return np.zeros(s_arr.shape)

    def band(self, s_lo: float, s_hi: float, d_lo: float, d_hi: float) -> shapely.Polygon:
        """The region ``s_lo <= s <= s_hi``, ``d_lo <= d <= d_hi`` in the mine frame.

        A rectangle on a straight roadway; with bends its curved edges are chords within
        ``CHORD_TOL_M`` of the offset arcs (``CentreLine.band``, which raises InvalidGeometry if
        an offset reaches an arc's centre or the band overlaps itself).

        >>> [round(b, 9) for b in Roadway().band(0.0, 4.0, 0.0, 1.0).bounds]  # left of +Y: -X
        [1.0, 0.0, 2.0, 4.0]
        """
        if self.centre_line is not None:
            return self.centre_line.band(s_lo, s_hi, d_lo, d_hi, CHORD_TOL_M)
        ring = np.array([[s_lo, d_lo], [s_hi, d_lo], [s_hi, d_hi], [s_lo, d_hi]])
        return shapely.Polygon(self.to_mine(ring))

    def corridor(self, s_min: float, s_max: float) -> shapely.Polygon:
        """The designed corridor |d| <= width/2 between s_min and s_max, in the mine frame."""
        hw = self.half_width_m
        return self.band(s_min, s_max, -hw, hw)

    def left_side(self, s_min: float, s_max: float, depth_m: float) -> shapely.Polygon:
        """The band left of the centre line (d from 0 to depth_m) between s_min and s_max."""
        return self.band(s_min, s_max, 0.0, depth_m)
