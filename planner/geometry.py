"""Exact excavation geometry: the region swept by the body along a path, and its areas.

The swept region is the union of the footprints at ``samples_per_step`` sub-poses of every exact
arc, plus, for every corner and every pair of consecutive sub-poses, the quadrilateral between the
corner's two positions and the reference point's two positions. The union alone misses thin
scallops beside each corner's path (an error of first order in the sample spacing); the
quadrilaterals fill them up to the circular segments under each corner's chord, a second-order
error (docs/model.md, "Excavation area"). Consecutive footprints are never joined by their convex
hull: under rotation that hull covers ground the body never touches.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike

from planner.errors import InvalidParameter
from planner.plan import AreaMetrics
from planner.roadway import Roadway
from planner.vehicle import CORNERS, FloatArray, Vehicle, body_points, subposes

Region = shapely.Polygon | shapely.MultiPolygon

DEFAULT_SAMPLES_PER_STEP = 4
"""Sub-poses per step.  TODO measured below."""

_BAND_MARGIN_M = 1.0
"""How far the corridor and the half-plane bands reach beyond the region's extent [m]."""


def _closed_rings(corners: FloatArray) -> FloatArray:
    """Close rings of shape (..., k, 2) into (..., k+1, 2)."""
    return np.concatenate([corners, corners[..., :1, :]], axis=-2)


def _corner_array(poses: FloatArray, vehicle: Vehicle) -> FloatArray:
    """Corners at every pose, counter-clockwise, shape (..., 4, 2)."""
    points = body_points(poses, vehicle)
    return np.stack([points[name] for name in CORNERS], axis=-2)


def footprints(poses: ArrayLike, vehicle: Vehicle) -> np.ndarray:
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
    return shapely.polygons(_closed_rings(_corner_array(p, vehicle)))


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
        Sub-poses per step (at equal fractions of the arc, the step's end included).

    Returns
    -------
    shapely.Polygon or shapely.MultiPolygon
        The swept region (mine frame, metres).

    Examples
    --------
    A straight step of 2 m sweeps ``L*W + W*2``:

    >>> region = swept_region([0.0, 0.0, 0.0], [2.0], [0.0], Vehicle())
    >>> round(float(region.area), 9)
    33.6
    """
    v_arr, w_arr = _controls(v, omega)
    if isinstance(samples_per_step, bool) or not isinstance(samples_per_step, int | np.integer):
        raise InvalidParameter("samples_per_step", f"must be an integer, got {samples_per_step!r}")
    start = np.asarray(start_pose, dtype=float)
    if start.shape != (3,):
        raise InvalidParameter("start_pose", f"must have shape (3,), got {start.shape}")
    if v_arr.size == 0:
        return footprints(start[None, :], vehicle)[0]  # type: ignore[no-any-return]

    poses = subposes(start, v_arr, w_arr, int(samples_per_step))  # (K, 3)
    points = body_points(poses, vehicle)
    corners = np.stack([points[name] for name in CORNERS], axis=0)  # (4, K, 2)
    ref = np.broadcast_to(points["reference"], corners.shape)  # (4, K, 2)
    # ring c_j -> c_{j+1} -> P_{j+1} -> P_j, shape (4, K-1, 4, 2)
    quad_rings = np.stack([corners[:, :-1], corners[:, 1:], ref[:, 1:], ref[:, :-1]], axis=-2)
    quads = shapely.polygons(_closed_rings(quad_rings.reshape(-1, 4, 2)))
    # A quad is a bow-tie where the corner's segment to P crosses its next position (the
    # instantaneous centre of rotation lies beside that segment); keep both lobes, drop collapses.
    bad = ~shapely.is_valid(quads)
    quads[bad] = shapely.make_valid(quads[bad], method="structure", keep_collapsed=False)
    parts = np.concatenate([shapely.polygons(_closed_rings(np.moveaxis(corners, 0, -2))), quads])
    return shapely.union_all(parts)  # type: ignore[no-any-return]


def _band(roadway: Roadway, s_lo: float, s_hi: float, d_lo: float, d_hi: float) -> shapely.Polygon:
    """The roadway-frame box ``s_lo <= s <= s_hi``, ``d_lo <= d <= d_hi`` in the mine frame."""
    ring = np.array([[s_lo, d_lo], [s_hi, d_lo], [s_hi, d_hi], [s_lo, d_hi]])
    return shapely.Polygon(roadway.to_mine(ring))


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
    >>> [round(a, 9) for a in (m.derived_area_m2, m.overcut_left_m2, m.overcut_right_m2)]
    [2.8, 2.8, 0.0]
    """
    start_fp = footprints(np.asarray(start_pose, dtype=float)[None, :], vehicle)[0]
    x0, y0, x1, y1 = region.bounds
    # |d| and s are affine in (x, y): their extremes over the region lie at the bounding box corners
    sd = roadway.to_road(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    s_lo = float(sd[:, 0].min()) - _BAND_MARGIN_M
    s_hi = float(sd[:, 0].max()) + _BAND_MARGIN_M
    depth = max(float(np.abs(sd[:, 1]).max()), roadway.half_width_m) + _BAND_MARGIN_M
    derived = shapely.difference(region, shapely.union(roadway.corridor(s_lo, s_hi), start_fp))
    left = shapely.intersection(derived, _band(roadway, s_lo, s_hi, 0.0, depth))
    right = shapely.intersection(derived, _band(roadway, s_lo, s_hi, -depth, 0.0))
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
    """Swept region of a path and its area metrics: ``swept_region`` then ``area_metrics``."""
    region = swept_region(start_pose, v, omega, vehicle, samples_per_step)
    return region, area_metrics(region, start_pose, roadway, vehicle)
