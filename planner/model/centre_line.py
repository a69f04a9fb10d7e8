"""A designed centre line of straight and circular elements: its roadway frame and offset curves.

Chainage ``s`` [m] runs from the start point along the elements in order; each element starts
with the end heading of the one before (tangent-continuous, as a surveyor lists a road: tangent
lengths, curve lengths and radii). Behind ``s = 0`` the roadway already driven continues straight
along the start heading, and beyond the last element the line continues straight along the end
tangent ("ends flat"). ``d`` [m] is the signed lateral offset, left of the direction of travel
positive, and a roadway-frame heading is relative to the tangent at that chainage.

``to_road`` is the closest-point projection onto that extended line: orthogonal onto a straight
piece, radial onto an arc. It is unique, and ``to_road(to_mine((s, d))) == (s, d)``, where
``|d|`` is below the smallest radius (the line's local reach) and the roadway does not come back
within twice that radius of itself (docs/model.md, "Roadways with bends").

Offset curves are sampled so that the sagitta of each chord, ``r (1 - cos(dphi / 2))`` for an
arc of offset radius ``r = R - d`` (left bend) or ``R + d`` (right bend) and chord angle
``dphi``, is at most the given chord tolerance.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal, TypeAlias

import numpy as np
import shapely
from numpy.typing import ArrayLike

from planner.model._checks import finite, positive
from planner.model.errors import InvalidGeometry, InvalidParameter
from planner.model.units import FloatArray, wrap_angle

Direction: TypeAlias = Literal["left", "right"]
"""Which way an arc turns, seen in the direction of travel."""

MAX_ELEMENTS = 64
"""Most elements one centre line may have (a mine plan's roadway has a handful)."""

_MAX_CHORD_RAD = math.pi / 4
"""Largest angle one chord of an offset arc may span, whatever the tolerance [rad]."""

_FOOT_SLACK_M = 1e-9
"""How far outside its element a projection foot may fall and still count [m]: a point on the
normal at a joint must find a foot on one side or the other despite rounding."""

_ELEMENT = "roadway.centre_line.elements[]"


@dataclass(frozen=True)
class LineElement:
    """A straight tangent of the centre line."""

    length_m: float
    """Length along the line [m], > 0."""

    def __post_init__(self) -> None:
        positive(f"{_ELEMENT}.length_m", self.length_m)

    @property
    def curvature_per_m(self) -> float:
        """Signed curvature, left positive: 0 on a straight [1/m]."""
        return 0.0


@dataclass(frozen=True)
class ArcElement:
    """A circular curve of the centre line, turning less than a full circle."""

    length_m: float
    """Length along the arc [m], > 0."""
    radius_m: float
    """Radius of the centre line on this arc [m], > 0."""
    direction: Direction
    """``"left"`` (counter-clockwise, seen from above) or ``"right"``."""

    def __post_init__(self) -> None:
        positive(f"{_ELEMENT}.length_m", self.length_m)
        positive(f"{_ELEMENT}.radius_m", self.radius_m)
        if self.direction not in ("left", "right"):
            raise InvalidParameter(
                f"{_ELEMENT}.direction", f"must be 'left' or 'right', got {self.direction!r}"
            )
        if self.sweep_rad >= 2.0 * math.pi:
            raise InvalidParameter(
                f"{_ELEMENT}.length_m",
                f"an arc must turn less than a full circle: length_m / radius_m = "
                f"{self.sweep_rad:g} rad >= 2 pi",
            )

    @property
    def sweep_rad(self) -> float:
        """Angle the arc turns through, ``length_m / radius_m`` [rad]."""
        return self.length_m / self.radius_m

    @property
    def curvature_per_m(self) -> float:
        """Signed curvature, left positive: ``+-1 / radius_m`` [1/m]."""
        return (1.0 if self.direction == "left" else -1.0) / self.radius_m


Element: TypeAlias = LineElement | ArcElement
"""One element of a centre line."""


@dataclass(frozen=True)
class _Joints:
    """The poses where elements meet, from the start (index 0) to the end (index n)."""

    s_m: FloatArray  # (n+1,) chainage
    x_m: FloatArray  # (n+1,)
    y_m: FloatArray  # (n+1,)
    heading_rad: FloatArray  # (n+1,) unwrapped: start heading plus the turning so far
    curvature_per_m: FloatArray  # (n,) of each element, left positive
    length_m: FloatArray  # (n,)


@dataclass(frozen=True)
class CentreLine:
    """A tangent-continuous chain of straights and arcs, with straight extensions at both ends.

    Examples
    --------
    A quarter circle of radius 10 m turning left from the origin, heading east:

    >>> cl = CentreLine(0.0, 0.0, 0.0, (ArcElement(5 * math.pi, 10.0, "left"),))
    >>> cl.pose_at(5 * math.pi).round(6).tolist()  # its end: (10, 10) heading north
    [10.0, 10.0, 1.570796]
    >>> cl.to_road([6.0, 10.0 - 12.0 * math.cos(math.pi / 6)]).round(6).tolist()
    [5.235988, -2.0]
    """

    start_x_m: float
    """Mine-frame x of the start point, chainage 0 [m]."""
    start_y_m: float
    """Mine-frame y of the start point [m]."""
    heading_rad: float
    """Heading of the first tangent at the start, from +X counter-clockwise [rad]."""
    elements: tuple[Element, ...]
    """The elements in order of chainage, 1 to ``MAX_ELEMENTS`` of them."""

    def __post_init__(self) -> None:
        finite("roadway.centre_line.start.x_m", self.start_x_m)
        finite("roadway.centre_line.start.y_m", self.start_y_m)
        finite("roadway.centre_line.heading_deg", self.heading_rad)
        if not isinstance(self.elements, tuple | list):
            raise InvalidParameter(
                "roadway.centre_line.elements",
                f"must be a sequence of elements, got {type(self.elements).__name__}",
            )
        object.__setattr__(self, "elements", tuple(self.elements))
        if not 1 <= len(self.elements) <= MAX_ELEMENTS:
            raise InvalidParameter(
                "roadway.centre_line.elements",
                f"must have 1 to {MAX_ELEMENTS} elements, got {len(self.elements)}",
            )
        for i, element in enumerate(self.elements):
            if not isinstance(element, LineElement | ArcElement):
                raise InvalidParameter(
                    f"roadway.centre_line.elements[{i}]",
                    f"must be a LineElement or an ArcElement, got {type(element).__name__}",
                )

    @property
    def length_m(self) -> float:
        """Chainage of the end of the last element [m]."""
        return float(self._joints.s_m[-1])

    @property
    def min_radius_m(self) -> float:
        """Smallest arc radius (``inf`` without arcs) [m]: the reach of the projection."""
        radii = [e.radius_m for e in self.elements if isinstance(e, ArcElement)]
        return min(radii, default=math.inf)

    @cached_property
    def _joints(self) -> _Joints:
        n = len(self.elements)
        s, x, y, h = np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)
        x[0], y[0], h[0] = self.start_x_m, self.start_y_m, self.heading_rad
        k = np.array([e.curvature_per_m for e in self.elements])
        length = np.array([e.length_m for e in self.elements])
        for i in range(n):
            # the exact arc as a chord, no division by the curvature (docs/model.md, "The arc step")
            half = k[i] * length[i] / 2.0
            chord = length[i] * np.sinc(half / np.pi)
            s[i + 1] = s[i] + length[i]
            x[i + 1] = x[i] + chord * math.cos(h[i] + half)
            y[i + 1] = y[i] + chord * math.sin(h[i] + half)
            h[i + 1] = h[i] + 2.0 * half
        return _Joints(s, x, y, h, k, length)

    def _locate(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Joint index, distance from it and curvature of the piece holding each chainage."""
        j = self._joints
        n = len(self.elements)
        element = np.clip(np.searchsorted(j.s_m, s, side="right") - 1, 0, n - 1)
        before, after = s < 0.0, s > j.s_m[-1]
        base = np.where(after, n, element)
        curvature = np.where(before | after, 0.0, j.curvature_per_m[element])
        return base, s - j.s_m[base], curvature

    def pose_at(self, s: ArrayLike) -> FloatArray:
        """Centre-line poses at chainages ``s`` (...,) [m]: (..., 3) = (x [m], y [m], heading).

        The heading is the tangent's, continuous in ``s`` (not wrapped) [rad]; before 0 and past
        ``length_m`` the pose moves straight along the end tangents.

        >>> CentreLine(1.0, 2.0, 0.0, (LineElement(3.0),)).pose_at([-1.0, 5.0]).tolist()
        [[0.0, 2.0, 0.0], [6.0, 2.0, 0.0]]
        """
        s_arr = np.asarray(s, dtype=float)
        j = self._joints
        base, u, k = self._locate(s_arr)
        half = k * u / 2.0
        chord = u * np.sinc(half / np.pi)
        h0 = j.heading_rad[base]
        x = j.x_m[base] + chord * np.cos(h0 + half)
        y = j.y_m[base] + chord * np.sin(h0 + half)
        return np.stack([x, y, h0 + 2.0 * half], axis=-1)

    def curvature_at(self, s: ArrayLike) -> FloatArray:
        """Signed curvature at chainages ``s`` (...,) [1/m], left positive.

        Piecewise constant: an element's own on ``[start, end)`` (the last one's up to its end
        included), 0 on the straight extensions.

        >>> cl = CentreLine(0.0, 0.0, 0.0, (LineElement(2.0), ArcElement(1.0, 4.0, "right")))
        >>> cl.curvature_at([-1.0, 1.0, 2.0, 3.0, 3.5]).tolist()
        [0.0, 0.0, -0.25, -0.25, 0.0]
        """
        return self._locate(np.asarray(s, dtype=float))[2]

    def to_road(self, points: ArrayLike) -> FloatArray:
        """Mine-frame points (..., 2) [m] to roadway coordinates (..., 2) = (s, d) [m].

        The closest point of the extended centre line: every element (and each extension) whose
        chainage range holds the foot of its perpendicular is a candidate, orthogonal onto a
        straight and radial onto an arc, and the one with the least ``|d|`` wins. Unique where
        ``|d| < min_radius_m`` on a roadway that does not come back within twice that of itself;
        ``to_mine(to_road(p)) == p`` holds everywhere (up to rounding).
        """
        q = np.asarray(points, dtype=float)
        flat = q.reshape(-1, 1, 2)  # (N, 1, 2) against the candidates
        j = self._joints
        n = len(self.elements)
        straight = np.flatnonzero(j.curvature_per_m == 0.0)
        arcs = np.flatnonzero(j.curvature_per_m != 0.0)

        # straights: the backward extension (from joint 0), the line elements, the forward one
        base = np.concatenate([[0], straight, [n]])
        lo = np.concatenate([[-np.inf], np.zeros(straight.size), [0.0]])
        hi = np.concatenate([[0.0], j.length_m[straight], [np.inf]])
        h = j.heading_rad[base]
        t = np.stack([np.cos(h), np.sin(h)], axis=-1)  # (m, 2) tangents
        rel = flat - np.stack([j.x_m[base], j.y_m[base]], axis=-1)
        u = rel[..., 0] * t[:, 0] + rel[..., 1] * t[:, 1]
        d = rel[..., 1] * t[:, 0] - rel[..., 0] * t[:, 1]
        ok = (u >= lo - _FOOT_SLACK_M) & (u <= hi + _FOOT_SLACK_M)
        s_all, d_all, ok_all = [j.s_m[base] + u], [d], [ok]

        if arcs.size:
            k = j.curvature_per_m[arcs]
            sign, radius = np.sign(k), 1.0 / np.abs(k)
            h = j.heading_rad[arcs]
            normal = np.stack([-np.sin(h), np.cos(h)], axis=-1)
            centre = np.stack([j.x_m[arcs], j.y_m[arcs]], axis=-1) + normal / k[:, None]
            to_start = -sign[:, None] * normal  # unit vector from the centre to the arc's start
            r = flat - centre
            cross = to_start[:, 0] * r[..., 1] - to_start[:, 1] * r[..., 0]
            dot = to_start[:, 0] * r[..., 0] + to_start[:, 1] * r[..., 1]
            sweep = j.length_m[arcs] / radius
            # angle turned from the start in the arc's own sense, its cut placed mid-way in the
            # part of the circle the arc does not cover, so feet near either end stay continuous
            gap = (2.0 * np.pi - sweep) / 2.0
            phi = np.mod(sign * np.arctan2(cross, dot) + gap, 2.0 * np.pi) - gap
            u = radius * phi
            ok = (u >= -_FOOT_SLACK_M) & (u <= j.length_m[arcs] + _FOOT_SLACK_M)
            s_all.append(j.s_m[arcs] + u)
            d_all.append(sign * (radius - np.hypot(r[..., 0], r[..., 1])))
            ok_all.append(ok)

        s_c, d_c = np.concatenate(s_all, axis=-1), np.concatenate(d_all, axis=-1)
        # some candidate always holds the closest point (the extensions are unbounded and the
        # line is C1, so the nearest point is a perpendicular foot); inf only guards rounding
        score = np.where(np.concatenate(ok_all, axis=-1), np.abs(d_c), np.inf)
        best = np.argmin(score, axis=-1)[:, None]
        sd = np.concatenate(
            [np.take_along_axis(s_c, best, -1), np.take_along_axis(d_c, best, -1)], axis=-1
        )
        return sd.reshape(q.shape)

    def to_mine(self, road: ArrayLike) -> FloatArray:
        """Roadway coordinates (..., 2) = (s, d) [m] to mine-frame points (..., 2) [m].

        >>> cl = CentreLine(0.0, 0.0, 0.0, (ArcElement(5 * math.pi, 10.0, "left"),))
        >>> cl.to_mine([5 * math.pi, 2.0]).round(6).tolist()  # 2 m left of (10, 10), north
        [8.0, 10.0]
        """
        sd = np.asarray(road, dtype=float)
        pose = self.pose_at(sd[..., 0])
        d = sd[..., 1]
        return np.stack(
            [pose[..., 0] - d * np.sin(pose[..., 2]), pose[..., 1] + d * np.cos(pose[..., 2])],
            axis=-1,
        )

    def pose_to_road(self, poses: ArrayLike) -> FloatArray:
        """Mine-frame poses (..., 3) to (s, d, heading relative to the tangent at s, wrapped)."""
        p = np.asarray(poses, dtype=float)
        sd = self.to_road(p[..., :2])
        tangent = self.pose_at(sd[..., 0])[..., 2:3]
        return np.concatenate([sd, wrap_angle(p[..., 2:3] - tangent)], axis=-1)

    def pose_to_mine(self, road_poses: ArrayLike) -> FloatArray:
        """Roadway poses (..., 3) to mine-frame poses (..., 3), heading wrapped to (-pi, pi]."""
        q = np.asarray(road_poses, dtype=float)
        tangent = self.pose_at(q[..., 0])[..., 2:3]
        return np.concatenate([self.to_mine(q[..., :2]), wrap_angle(q[..., 2:3] + tangent)], -1)

    def offset_polyline(self, s_lo: float, s_hi: float, d: float, chord_tol_m: float) -> FloatArray:
        """Points (K, 2) [m] of the offset curve at lateral offset ``d`` [m], ``s_lo`` to ``s_hi``.

        Vertices lie on the curve, at both ends and at every joint in between; an arc piece of
        offset radius ``r = R (1 - kappa d)`` (kappa the signed curvature, ``|kappa| = 1/R``) is
        cut into equal chords of angle ``dphi`` with sagitta ``r (1 - cos(dphi / 2))`` at most
        ``chord_tol_m`` (and ``dphi <= pi / 4``); a straight piece is one chord.

        Raises
        ------
        InvalidGeometry
            If ``d`` reaches the centre of an arc between ``s_lo`` and ``s_hi`` (``r <= 0``).

        >>> cl = CentreLine(0.0, 0.0, 0.0, (LineElement(4.0),))
        >>> cl.offset_polyline(-1.0, 6.0, 1.5, 1e-4).tolist()  # joints at 0 and 4 kept
        [[-1.0, 1.5], [0.0, 1.5], [4.0, 1.5], [6.0, 1.5]]
        """
        for name, value in (("s_lo", s_lo), ("s_hi", s_hi), ("d", d)):
            finite(name, value)
        positive("chord_tol_m", chord_tol_m)
        if not s_hi > s_lo:
            raise InvalidParameter("s_hi", f"must be > s_lo = {s_lo!r}, got {s_hi!r}")
        joints = self._joints.s_m
        breaks = np.concatenate([[s_lo], joints[(joints > s_lo) & (joints < s_hi)], [s_hi]])
        chainages = []
        for a, b in itertools.pairwise(breaks):
            k = float(self._locate(np.asarray((a + b) / 2.0))[2])
            count = 1
            if k != 0.0:
                offset_radius_m = (1.0 - k * d) / abs(k)
                if offset_radius_m <= 0.0:
                    raise InvalidGeometry(
                        "d",
                        f"offset {d:g} m reaches past the centre of the arc of radius "
                        f"{1.0 / abs(k):g} m at chainage {a:g} to {b:g} m",
                    )
                # sagitta 2 r sin^2(dphi / 4) <= tol, the cancellation-free form of r (1 - cos)
                ratio = chord_tol_m / (2.0 * offset_radius_m)
                dphi_max = 4.0 * math.asin(math.sqrt(ratio)) if ratio < 1.0 else math.pi
                count = math.ceil(abs(k) * (b - a) / min(dphi_max, _MAX_CHORD_RAD))
            chainages.append(a + (b - a) * np.arange(count) / count)
        chainages.append(np.array([s_hi]))
        s = np.concatenate(chainages)
        return self.to_mine(np.stack([s, np.full_like(s, d)], axis=-1))

    def band(
        self, s_lo: float, s_hi: float, d_lo: float, d_hi: float, chord_tol_m: float
    ) -> shapely.Polygon:
        """The region ``s_lo <= s <= s_hi``, ``d_lo <= d <= d_hi`` as a polygon (mine frame).

        Its two curved edges are ``offset_polyline`` at ``d_lo`` and ``d_hi`` (counter-clockwise
        ring). The chords of the edge away from an arc's centre cut inside the exact region and
        those of the edge toward it bulge out, each chord's segment less than ``chord_tol_m``
        times the chord, so the area is exact to ``chord_tol_m`` times the longer curved edge.

        Raises
        ------
        InvalidGeometry
            If an offset reaches an arc's centre, or the band overlaps itself (the roadway comes
            back on itself within the band).

        >>> cl = CentreLine(0.0, 0.0, 0.0, (ArcElement(10.0, 10.0, "left"),))
        >>> round(cl.band(0.0, 10.0, -2.5, 2.5, 1e-4).area, 3)  # exact: theta R w = 50
        50.0
        """
        finite("d_lo", d_lo)
        finite("d_hi", d_hi)
        if not d_hi > d_lo:
            raise InvalidParameter("d_hi", f"must be > d_lo = {d_lo!r}, got {d_hi!r}")
        lower = self.offset_polyline(s_lo, s_hi, d_lo, chord_tol_m)
        upper = self.offset_polyline(s_lo, s_hi, d_hi, chord_tol_m)
        polygon = shapely.Polygon(np.concatenate([lower, upper[::-1]]))
        if not polygon.is_valid:
            raise InvalidGeometry(
                "roadway.centre_line",
                f"the band s in [{s_lo:g}, {s_hi:g}] m, d in [{d_lo:g}, {d_hi:g}] m overlaps "
                "itself: the roadway comes back on itself within it",
            )
        return polygon
