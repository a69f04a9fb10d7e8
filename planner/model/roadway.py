"""The designed roadway: a straight centre line of any position and heading, and its corridor.

The roadway frame has ``s`` along the line (from the line's point, in the line's direction)
and ``d`` the signed lateral offset, left of the direction positive. Headings in the roadway
frame are relative to the line's heading and wrapped to (-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike

from planner.model._checks import finite, positive
from planner.model.units import FloatArray, wrap_angle


@dataclass(frozen=True)
class Roadway:
    """A straight designed roadway (defaults: the line x = 2 m along +Y, 5 m wide)."""

    point_x_m: float = 2.0
    """Mine-frame x of a point on the centre line."""
    point_y_m: float = 0.0
    """Mine-frame y of that point; s = 0 there."""
    heading_rad: float = math.pi / 2
    """Direction of the centre line, from +X counter-clockwise [rad]."""
    width_m: float = 5.0
    """Designed width; the corridor is |d| <= width_m / 2."""

    def __post_init__(self) -> None:
        finite("roadway.point.x_m", self.point_x_m)
        finite("roadway.point.y_m", self.point_y_m)
        finite("roadway.heading_deg", self.heading_rad)
        positive("roadway.width_m", self.width_m)

    @property
    def half_width_m(self) -> float:
        return self.width_m / 2.0

    @property
    def direction(self) -> FloatArray:
        """Unit vector along the line."""
        return np.array([math.cos(self.heading_rad), math.sin(self.heading_rad)])

    @property
    def normal(self) -> FloatArray:
        """Unit vector to the left of the line."""
        return np.array([-math.sin(self.heading_rad), math.cos(self.heading_rad)])

    def to_road(self, points: ArrayLike) -> FloatArray:
        """Mine-frame points (..., 2) to roadway coordinates (..., 2) = (s, d).

        >>> Roadway().to_road([0.8, 3.0]).round(6).tolist()
        [3.0, 1.2]
        """
        rel = np.asarray(points, dtype=float) - np.array([self.point_x_m, self.point_y_m])
        return np.stack([rel @ self.direction, rel @ self.normal], axis=-1)

    def to_mine(self, road: ArrayLike) -> FloatArray:
        """Roadway coordinates (..., 2) = (s, d) to mine-frame points (..., 2)."""
        sd = np.asarray(road, dtype=float)
        origin = np.array([self.point_x_m, self.point_y_m])
        return origin + sd[..., :1] * self.direction + sd[..., 1:2] * self.normal

    def pose_to_road(self, poses: ArrayLike) -> FloatArray:
        """Mine-frame poses (..., 3) to roadway poses (s, d, heading relative to the line)."""
        p = np.asarray(poses, dtype=float)
        sd = self.to_road(p[..., :2])
        return np.concatenate([sd, wrap_angle(p[..., 2:3] - self.heading_rad)], axis=-1)

    def pose_to_mine(self, road_poses: ArrayLike) -> FloatArray:
        """Roadway poses (..., 3) to mine-frame poses (..., 3)."""
        q = np.asarray(road_poses, dtype=float)
        xy = self.to_mine(q[..., :2])
        return np.concatenate([xy, wrap_angle(q[..., 2:3] + self.heading_rad)], axis=-1)

    def corridor(self, s_min: float, s_max: float) -> shapely.Polygon:
        """The designed corridor |d| <= width/2 between s_min and s_max, in the mine frame."""
        hw = self.half_width_m
        ring = np.array([[s_min, -hw], [s_max, -hw], [s_max, hw], [s_min, hw]])
        return shapely.Polygon(self.to_mine(ring))

    def left_side(self, s_min: float, s_max: float, depth_m: float) -> shapely.Polygon:
        """The band left of the centre line (d from 0 to depth_m) between s_min and s_max."""
        ring = np.array([[s_min, 0.0], [s_max, 0.0], [s_max, depth_m], [s_min, depth_m]])
        return shapely.Polygon(self.to_mine(ring))
