"""Exact excavation geometry: the region swept by the body along a path, and its areas.

The swept region is the union of the footprints at ``samples_per_step`` sub-poses of every exact
arc, plus, for every corner and every pair of consecutive sub-poses, the quadrilateral between the
corner's two positions and the reference point's two positions. The union alone misses thin
scallops beside each corner's path (an error of first order in the sample spacing); the
quadrilaterals fill them up to the circular segments under each corner's chord, a second-order
error (docs/model.md, "Excavation area"). Consecutive footprints are never joined by their convex
hull: under rotation that hull covers ground the body never touches.

Four shortcuts leave that union unchanged (planner/planning/swept_pieces.py): quads lying
inside one of their two footprints are dropped; a quad twisted into a bow-tie is replaced by a
triangle that differs from it only inside a footprint (``untwisted``); a run of convex quads of
one corner is one polygon, its ribbon (``corner_ribbons``); and a run of footprints of one
heading is one rectangle (``body_runs``). GEOS's floating-point overlay can return wrong areas
for nearly coincident edges; degenerate paths (a body point creeping by under a micrometre) and the
area metrics therefore use snap-rounding on a nanometre grid.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from planner.model.errors import InvalidParameter
from planner.model.plan import AreaMetrics
from planner.model.plan import Region as Region  # what swept_region returns (mine frame)
from planner.model.roadway import Roadway
from planner.model.units import FloatArray
from planner.model.vehicle import CORNERS, Vehicle, body_points, subposes
from planner.planning.swept_pieces import (
    body_runs,
    closed_rings,
    corner_ribbons,
    inside_footprint,
    polygonal,
    untwisted,
)

# Sub-poses per step, measured (shapely 2.2, GEOS 3.14.1): area error of 15 steps of 0.8 m from
# the worked example (0.8, 0, 95 deg) against 200 sub-poses per step. It falls as 1/m^2; the
# footprints alone, without the quads, are first order (swept -1.80 % at m = 2, -0.19 % at 20).
#   m   swept, +-3 deg/step   swept, S   derived, +3 deg/step   derived, -3   derived, S
#   1   -0.143 %              -0.127 %   -0.140 %               -0.290 %      -0.728 %
#   2   -0.035 %              -0.032 %   -0.035 %               -0.071 %      -0.184 %
#   3   -0.016 %              -0.014 %   -0.016 %               -0.031 %      -0.082 %
#   4   -0.009 %              -0.008 %   -0.009 %               -0.018 %      -0.046 %
#   8   -0.002 %              -0.002 %   -0.002 %               -0.005 %      -0.011 %
# (S: -3 deg/step x 7, 0, +3 deg/step x 7.) m = 2 is the smallest count whose swept area is within
# 0.1 %; a derived area much smaller than the swept one has a larger relative error (the absolute
# error is about the same, 0.01-0.03 m^2 at m = 2), and m = 3 is the smallest with both within
# 0.1 % on all four plans. m = 3 costs about 5.5 ms for 20 steps.
# Time of `score`, 20 steps of 0.8 m (2-core container, min / median of 50): m = 2: +3 deg/step
# 4.0 / 4.2 ms, S-curve 3.9 / 4.1 ms, straight 3.2 / 3.4 ms; m = 4: 7.0 / 7.2 ms (+3 deg/step).
DEFAULT_SAMPLES_PER_STEP = 3
"""Sub-poses per step of the swept-region union: the smallest count at which both the swept and
the derived area (what the planner minimises) are within 0.1 % of 200 per step (measured above)."""


_TINY_MOVE_M = 1e-6
"""A body point moving by more than 0 and less than this in a sub-step makes the path degenerate:
its footprints and quads nearly coincide, which GEOS 3.14's floating-point overlay can union
wrongly (measured: wrong areas at sub-steps of 1e-15 m, none at 1e-12 m and above) [m]."""

_SNAP_GRID_M = 2.0**-30
"""Snap-rounding grid of the union of a degenerate path, ~0.93 nm (a power of two: exact) [m]."""

_BAND_MARGIN_M = 1.0
"""How far the corridor and the half-plane bands reach beyond the region's extent [m]."""
_BEND_DEPTH_SHARE = 0.95
"""On a bend, the left/right bands reach at most this share of the smallest radius: a region
reaching further lies outside the roadway frame's domain (docs/model.md, "Roadways with
bends")."""


def _corner_array(poses: FloatArray, vehicle: Vehicle) -> FloatArray:
    """Corners at every pose, counter-clockwise, shape (..., 4, 2)."""
    points = body_points(poses, vehicle)
    return np.stack([points[name] for name in CORNERS], axis=-2)


def footprints(poses: ArrayLike, vehicle: Vehicle) -> NDArray[np.object_]:
    """The body rectangle at every pose.

    Parameters
    ----------
    poses : array, shape (K, 3)
        Poses of the reference point P: ``(x [m], y [m], theta [rad])``.
    vehicle : Vehicle

    Returns
    -------
    numpy.ndarray of shapely.Polygon, shape (K,)
        Counter-clockwise rectangles of ``vehicle.length_m`` by ``vehicle.width_m`` [m].

    Examples
    --------
    >>> [fp] = footprints([[0.0, 0.0, 0.0]], Vehicle())
    >>> fp.bounds
    (-5.0, -1.4, 5.0, 1.4)
    >>> round(float(shapely.area(fp)), 9)
    28.0
    """
    p = np.asarray(poses, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidParameter("poses", f"must have shape (K, 3), got {p.shape}")
    rings: NDArray[np.object_] = shapely.polygons(closed_rings(_corner_array(p, vehicle)))
    return rings


def _controls(v: ArrayLike, omega: ArrayLike) -> tuple[FloatArray, FloatArray]:
    v_arr = np.asarray(v, dtype=float)
    w_arr = np.asarray(omega, dtype=float)
    if v_arr.ndim != 1 or w_arr.shape != v_arr.shape:
        raise InvalidParameter(
            "controls", f"v and omega must be 1-D of one length, got {v_arr.shape}, {w_arr.shape}"
        )
    if not (np.all(np.isfinite(v_arr)) and np.all(np.isfinite(w_arr))):
        raise InvalidParameter("controls", "v and omega must be finite")
    return v_arr, w_arr


def swept_region(
    start_pose: ArrayLike,
    v: ArrayLike,
    omega: ArrayLike,
    vehicle: Vehicle,
    samples_per_step: int = DEFAULT_SAMPLES_PER_STEP,
) -> Region:
    """Region swept by the body while P drives the arcs ``(v[k], omega[k])`` from ``start_pose``.

    Parameters
    ----------
    start_pose : array, shape (3,)
        ``(x [m], y [m], theta [rad])`` of P before the first step (mine frame).
    v : array, shape (n,)
        Arc length of each step [m/step]; ``n = 0`` gives the start footprint.
    omega : array, shape (n,)
        Heading change of each step [rad/step], left turn positive.
    vehicle : Vehicle
    samples_per_step : int
        Sub-poses per step, at equal fractions of each arc (the step's end included).

    Returns
    -------
    shapely.Polygon or shapely.MultiPolygon
        The swept region (mine frame) [m].

    Examples
    --------
    A straight step of 2 m sweeps ``L*W + W*2``:

    >>> region = swept_region([0.0, 0.0, 0.0], [2.0], [0.0], Vehicle())
    >>> round(float(region.area), 9)
    33.6
    """
    pieces, grid = _pieces(start_pose, v, omega, vehicle, samples_per_step)
    return _union(pieces, grid)


def _pieces(
    start_pose: ArrayLike, v: ArrayLike, omega: ArrayLike, vehicle: Vehicle, samples_per_step: int
) -> tuple[NDArray[np.object_], float | None]:
    """The polygons whose union is ``swept_region``'s, and the snap-rounding grid of that
    union (None: floating-point overlay) [m]."""
    v_arr, w_arr = _controls(v, omega)
    if (
        isinstance(samples_per_step, bool)
        or not isinstance(samples_per_step, int | np.integer)
        or samples_per_step < 1
    ):
        raise InvalidParameter(
            "samples_per_step", f"must be an integer >= 1, got {samples_per_step!r}"
        )
    start = np.asarray(start_pose, dtype=float)
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        raise InvalidParameter("start_pose", f"must be 3 finite numbers, got {start!r}")
    if v_arr.size == 0:
        return footprints(start[None, :], vehicle), None

    poses = subposes(start, v_arr, w_arr, int(samples_per_step))  # (K, 3)
    points = body_points(poses, vehicle)
    corners = np.stack([points[name] for name in CORNERS], axis=0)  # (4, K, 2)
    ref = np.broadcast_to(points["reference"], corners.shape)  # (4, K, 2)
    c0, c1, p0, p1 = corners[:, :-1], corners[:, 1:], ref[:, :-1], ref[:, 1:]  # (4, K-1, 2)
    # A quad whose four vertices lie in one of its two footprints lies in it (both are convex), so
    # it adds nothing: dropping those halves the union's cost and leaves the region unchanged.
    before, after = poses[:-1], poses[1:]
    redundant = (inside_footprint(c1, before, vehicle) & inside_footprint(p1, before, vehicle)) | (
        inside_footprint(c0, after, vehicle) & inside_footprint(p0, after, vehicle)
    )
    quads = shapely.polygons(closed_rings(np.stack([c0, c1, p1, p0], axis=-2)))  # (4, K-1)
    twisted = ~redundant & ~shapely.is_valid(quads)
    if np.any(twisted):
        p_in_next = np.broadcast_to(inside_footprint(p0[0], poses[1:], vehicle), twisted.shape)
        p_in_prev = np.broadcast_to(inside_footprint(p1[0], poses[:-1], vehicle), twisted.shape)
        quads[twisted] = untwisted(
            c0[twisted],
            c1[twisted],
            p0[twisted],
            p1[twisted],
            p_in_next[twisted],
            p_in_prev[twisted],
        )
    # Snap-rounding is robust where the floating-point overlay is not, at twice the cost: keep it
    # for degenerate paths (a body point creeping by far less than the geometry's size).
    # (max-abs, not a norm: a step of 1e-300 m squared underflows to 0)
    moved = np.max(np.abs(np.diff(np.concatenate([corners, ref[:1]]), axis=1)), axis=-1)
    grid = _SNAP_GRID_M if np.any((moved > 0.0) & (moved < _TINY_MOVE_M)) else None
    body = body_runs(poses, corners, vehicle)
    with np.errstate(all="ignore"):  # GEOS's snap-rounding raises floating-point flags inside
        if grid is None:
            pieces = [
                r
                for i in range(len(CORNERS))
                for r in corner_ribbons(c0[i], c1[i], p0[i], p1[i], quads[i], ~redundant[i])
            ]
        else:  # one strip per corner first: its quads share edges exactly, which GEOS unions fast
            pieces = [
                polygonal(shapely.union_all(quads[i][~redundant[i]], grid_size=grid))
                for i in range(len(CORNERS))
            ]
    return np.concatenate([body, pieces]), grid


def area_metrics(
    region: Region, start_pose: ArrayLike, roadway: Roadway, vehicle: Vehicle
) -> AreaMetrics:
    """Swept, derived (undesirable) and left/right overcut areas of a swept region [m^2].

    The derived region is ``region`` minus the designed corridor minus the start footprint (ground
    already excavated); its part left of the line's direction (``d > 0``) is the left overcut.

    Parameters
    ----------
    region : shapely.Polygon or shapely.MultiPolygon
        A swept region (mine frame), e.g. from ``swept_region``.
    start_pose : array, shape (3,)
        Pose of P where the path starts (mine frame, radians).
    roadway : Roadway
    vehicle : Vehicle

    Examples
    --------
    Driving 2 m along the default line with P on the corridor's left edge (x = -0.5) leaves
    half the body, 1.4 m wide, outside on the left:

    >>> import math
    >>> start = [-0.5, 0.0, math.pi / 2]
    >>> m = area_metrics(swept_region(start, [2.0], [0.0], Vehicle()), start, Roadway(), Vehicle())
    >>> [round(a, 6) for a in (m.derived_area_m2, m.overcut_left_m2, m.overcut_right_m2)]
    [2.8, 2.8, 0.0]
    """
    s_lo, s_hi, depth = _road_extent(region, roadway)
    derived = derived_region(region, start_pose, roadway, vehicle)
    grid = _SNAP_GRID_M
    with np.errstate(all="ignore"):  # GEOS's snap-rounding raises floating-point flags inside
        left = shapely.intersection(derived, roadway.band(s_lo, s_hi, 0.0, depth), grid_size=grid)
        right = shapely.intersection(derived, roadway.band(s_lo, s_hi, -depth, 0.0), grid_size=grid)
    return AreaMetrics(
        swept_area_m2=float(shapely.area(region)),
        derived_area_m2=float(shapely.area(derived)),
        overcut_left_m2=float(shapely.area(left)),
        overcut_right_m2=float(shapely.area(right)),
    )


def score(
    start_pose: ArrayLike,
    v: ArrayLike,
    omega: ArrayLike,
    vehicle: Vehicle,
    roadway: Roadway,
    samples_per_step: int = DEFAULT_SAMPLES_PER_STEP,
) -> tuple[Region, AreaMetrics]:
    """Swept region of a path and its area metrics (those of ``area_metrics``; the cut as
    ``cut_areas`` finds it), from one set of the region's pieces."""
    pieces, grid = _pieces(start_pose, v, omega, vehicle, samples_per_step)
    region = _union(pieces, grid)
    derived, left, right = _cut(pieces, grid, start_pose, roadway, vehicle)
    return region, AreaMetrics(float(shapely.area(region)), derived, left, right)


def cut_areas(
    start_pose: ArrayLike,
    v: ArrayLike,
    omega: ArrayLike,
    vehicle: Vehicle,
    roadway: Roadway,
    samples_per_step: int = DEFAULT_SAMPLES_PER_STEP,
) -> tuple[float, float, float]:
    """Derived, left and right overcut areas of a path [m^2], as ``area_metrics`` of its swept
    region gives them, without the whole region on a straight roadway.

    Each piece of the region is the convex hull of its vertices and the corridor a convex
    strip, so a piece within the corridor cuts nothing: the derived region is the union of the
    other pieces minus the corridor and the start footprint, and those are usually few (on a
    bend, whose corridor is not convex, every piece counts).

    >>> import math
    >>> start = [-0.5, 0.0, math.pi / 2]  # P on the corridor's left edge, 2 m along the line
    >>> [round(a, 6) for a in cut_areas(start, [2.0], [0.0], Vehicle(), Roadway())]
    [2.8, 2.8, 0.0]
    """
    pieces, grid = _pieces(start_pose, v, omega, vehicle, samples_per_step)
    return _cut(pieces, grid, start_pose, roadway, vehicle)


def _cut(
    pieces: NDArray[np.object_],
    grid: float | None,
    start_pose: ArrayLike,
    roadway: Roadway,
    vehicle: Vehicle,
) -> tuple[float, float, float]:
    """``cut_areas`` from the region's pieces and their union's grid (``_pieces``)."""
    if roadway.centre_line is None:
        s_lo, s_hi, _ = _road_extent(shapely.box(*shapely.total_bounds(pieces)), roadway)
        corridor = roadway.corridor(s_lo, s_hi)
        shapely.prepare(corridor)
        pieces = pieces[~shapely.within(pieces, corridor)]
    cutting = _union(pieces, grid)
    if cutting.is_empty:  # (an empty piece, such as a collapsed quad, is not within anything)
        return 0.0, 0.0, 0.0
    m = area_metrics(cutting, start_pose, roadway, vehicle)
    return m.derived_area_m2, m.overcut_left_m2, m.overcut_right_m2


def _union(pieces: NDArray[np.object_], grid: float | None) -> Region:
    """The union of polygons as a Polygon or MultiPolygon (snap-rounded on ``grid`` if given)."""
    if pieces.size == 1:
        one: Region = pieces[0]
        return one
    with np.errstate(all="ignore"):  # GEOS's snap-rounding raises floating-point flags inside
        return polygonal(shapely.union_all(pieces, grid_size=grid))


def _road_extent(region: Region, roadway: Roadway) -> tuple[float, float, float]:
    """``(s_lo, s_hi, depth)`` [m]: the region's extent along the line and its largest ``|d|``
    (at least the corridor's half width), each widened by ``_BAND_MARGIN_M``."""
    if roadway.centre_line is None:
        x0, y0, x1, y1 = region.bounds
        # |d| and s are affine in (x, y): their extremes lie at the bounding box corners
        sd = roadway.to_road(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    else:  # on a bend they are not affine: take the region's own vertices (its edges are
        # short chords of sub-poses, far shorter than the band margin)
        sd = roadway.to_road(shapely.get_coordinates(region))
    s_lo = float(sd[:, 0].min()) - _BAND_MARGIN_M
    s_hi = float(sd[:, 0].max()) + _BAND_MARGIN_M
    depth = max(float(np.abs(sd[:, 1]).max()), roadway.half_width_m) + _BAND_MARGIN_M
    if roadway.centre_line is not None:  # an offset curve may not pass an arc's centre
        depth = min(depth, _BEND_DEPTH_SHARE * roadway.centre_line.min_radius_m)
    return s_lo, s_hi, depth


def derived_region(
    region: Region, start_pose: ArrayLike, roadway: Roadway, vehicle: Vehicle
) -> Region:
    """The derived (undesirable) part of a swept region: outside the corridor and the start
    footprint, the ground the path excavates that the design did not ask for.

    Parameters
    ----------
    region : shapely.Polygon or shapely.MultiPolygon
        A swept region (mine frame), e.g. from ``swept_region``.
    start_pose : array, shape (3,)
        Pose of P where the path starts (mine frame, radians): its footprint is already
        excavated.
    roadway : Roadway
    vehicle : Vehicle

    Returns
    -------
    shapely.Polygon or shapely.MultiPolygon
        ``region`` minus the corridor minus the start footprint (mine frame) [m], on the
        nanometre snap-rounding grid; its area is ``area_metrics``'s ``derived_area_m2``.

    Examples
    --------
    P on the corridor's left edge (x = -0.5) drives 2 m along the default line (x = 2, north):
    the body, 2.8 m wide, sticks 1.4 m out on the left, and only the 2 m beyond the start
    footprint's front edge (y = 5) are new ground:

    >>> import math
    >>> start = [-0.5, 0.0, math.pi / 2]
    >>> region = swept_region(start, [2.0], [0.0], Vehicle())
    >>> derived = derived_region(region, start, Roadway(), Vehicle())
    >>> [round(c, 6) for c in derived.bounds], round(float(derived.area), 6)
    ([-1.9, 5.0, -0.5, 7.0], 2.8)
    """
    start_fp = footprints(np.asarray(start_pose, dtype=float)[None, :], vehicle)[0]
    s_lo, s_hi, _ = _road_extent(region, roadway)
    # Snap-rounded overlays: a region unioned on the grid (a degenerate path) has edges within a
    # nanometre of the start footprint's, where the floating-point overlay can fail.
    grid = _SNAP_GRID_M
    with np.errstate(all="ignore"):  # GEOS's snap-rounding raises floating-point flags inside
        excavated = polygonal(shapely.union(roadway.corridor(s_lo, s_hi), start_fp, grid_size=grid))
        return polygonal(shapely.difference(region, excavated, grid_size=grid))
