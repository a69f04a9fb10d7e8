"""The pieces of the swept region's union (planner/planning/geometry.py): footprint rings, the
quads between a corner's and the reference point's consecutive positions, and the shortcuts that
leave their union unchanged (docs/model.md, "Excavation area")."""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray

from planner.model.plan import Region
from planner.model.units import FloatArray
from planner.model.vehicle import CORNERS, Vehicle

INSIDE_TOL_M = 1e-9
"""Slack of the point-in-footprint test that drops redundant quads [m]: a dropped quad sticks out
of its footprint by at most this much, so the region loses at most this times its perimeter."""


def closed_rings(corners: FloatArray) -> FloatArray:
    """Close rings of shape (..., k, 2) into (..., k+1, 2)."""
    return np.concatenate([corners, corners[..., :1, :]], axis=-2)


def inside_footprint(points: FloatArray, poses: FloatArray, vehicle: Vehicle) -> NDArray[np.bool_]:
    """Whether ``points[..., :]`` (..., 2) lie in the footprint at ``poses`` (..., 3), closed."""
    rel = points - poses[..., :2]
    cos, sin = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    along = rel[..., 0] * cos + rel[..., 1] * sin
    lateral = rel[..., 1] * cos - rel[..., 0] * sin
    tol = INSIDE_TOL_M
    return (
        (along <= vehicle.reference_from_front_m + tol)
        & (along >= -vehicle.rear_from_reference_m - tol)
        & (np.abs(lateral) <= vehicle.width_m / 2.0 + tol)
    )


def untwisted(
    c0: FloatArray,
    c1: FloatArray,
    p0: FloatArray,
    p1: FloatArray,
    p0_in_next: NDArray[np.bool_],
    p1_in_prev: NDArray[np.bool_],
) -> NDArray[np.object_]:
    """Valid stand-ins for self-intersecting quads ``c0 c1 p1 p0`` (each (B, 2)), shape (B,).

    A quad c_j c_{j+1} P_{j+1} P_j twists into a bow-tie where the corner's segment to P crosses
    its next position (the instantaneous centre of rotation lies beside that segment) or the
    corner crosses P's path. If P_j lies in footprint j+1 (``p0_in_next``), the triangle
    c_j c_{j+1} P_j covers the bow-tie and differs from it only inside footprint j+1; mirrored
    with P_{j+1} in footprint j. So the union with the footprints is unchanged. The lobes of
    ``make_valid`` would touch their neighbours along nearly collinear edges, which GEOS 3.14
    sometimes unions wrongly (it dropped whole lobes in our tests); the triangles do not.
    """
    apex = np.where(p0_in_next[:, None], p0, p1)
    triangle = (p0_in_next | p1_in_prev)[:, None]
    # a triangle is a ring with its apex repeated; P leaving both footprints keeps the quad
    ring = np.stack([c0, c1, np.where(triangle, apex, p1), np.where(triangle, apex, p0)], axis=-2)
    fixed: NDArray[np.object_] = shapely.polygons(closed_rings(ring))
    broken = ~shapely.is_valid(fixed)  # collapsed triangles, and the rare quads kept above
    fixed[broken] = shapely.make_valid(fixed[broken], method="structure", keep_collapsed=False)
    return fixed


def body_runs(poses: FloatArray, corners: FloatArray, vehicle: Vehicle) -> NDArray[np.object_]:
    """The footprints at ``poses`` (K, 3), corners ``corners`` (4, K, 2), with every run of
    poses of one heading (a straight step, e.g. a follow-on step) merged into one rectangle:
    a rectangle moved forward along its own axis by less than its length at a time covers
    exactly the rectangle from its first rear edge to its last front edge."""
    theta = poses[:, 2]
    ahead = np.einsum(
        "kj,kj->k",
        np.diff(poses[:, :2], axis=0),
        np.stack([np.cos(theta[:-1]), np.sin(theta[:-1])], axis=1),
    )
    joined = (theta[1:] == theta[:-1]) & (ahead >= 0.0) & (ahead < vehicle.length_m)
    rings = np.moveaxis(corners, 0, -2)  # (K, 4, 2)
    if not joined.any():
        every: NDArray[np.object_] = shapely.polygons(closed_rings(rings))
        return every
    first = np.flatnonzero(np.concatenate([[True], ~joined]))  # the first pose of every run
    last = np.concatenate([first[1:] - 1, [theta.size - 1]])
    merged = rings[first].copy()
    front = [CORNERS.index("front_left"), CORNERS.index("front_right")]
    merged[:, front] = rings[last][:, front]
    runs: NDArray[np.object_] = shapely.polygons(closed_rings(merged))
    return runs


CONVEX_M2 = 1e-12
"""A quad is strictly convex when each of its four corner turns has a cross product beyond this
[m^2] (a swept quad's are 0.01-1 m^2), all of one sign."""


def corner_ribbons(
    c0: FloatArray,
    c1: FloatArray,
    p0: FloatArray,
    p1: FloatArray,
    quads: NDArray[np.object_],
    kept: NDArray[np.bool_],
) -> list[shapely.Geometry]:
    """The union of one corner's kept quads ``c0 c1 p1 p0`` (each (K-1, 2)), as a few polygons.

    A run of consecutive kept quads, each strictly convex and all turning one way, tiles the
    ribbon ``c_a .. c_b, P_b .. P_a`` when that ring is simple: their rings sum to its ring
    (the chords ``c_j P_j`` cancel), so the winding numbers add, and with every quad's 0 or 1
    and the ribbon's 0 or 1, no two quads overlap and their union is the ribbon. One valid
    polygon of 2(b - a + 2) vertices then stands for the run, and GEOS skips its b - a
    overlays. The other kept quads (twisted, or in a run whose ribbon is not simple) are
    unioned as one strip, as before.
    """
    turns = [
        turn_cross(c0, c1, p1),
        turn_cross(c1, p1, p0),
        turn_cross(p1, p0, c0),
        turn_cross(p0, c0, c1),
    ]
    sign = np.where(
        np.logical_and.reduce([t > CONVEX_M2 for t in turns]),
        1,
        np.where(np.logical_and.reduce([t < -CONVEX_M2 for t in turns]), -1, 0),
    )
    sign[~kept] = 0
    pieces: list[shapely.Geometry] = []
    rest = kept.copy()
    # runs of one nonzero sign: boundaries where the sign changes
    edges = np.flatnonzero(np.diff(np.concatenate([[0], sign, [0]])) != 0)
    starts, ends = edges[:-1], edges[1:]
    runs = [(a, b) for a, b in zip(starts, ends, strict=True) if sign[a] != 0 and b - a >= 2]
    if runs:
        rings = [
            np.concatenate([c0[a:b], c1[b - 1 : b], p1[a:b][::-1], p0[a : a + 1], c0[a : a + 1]])
            for a, b in runs
        ]
        ribbons = [shapely.Polygon(ring) for ring in rings]
        simple = shapely.is_valid(ribbons)
        for (a, b), ribbon, ok in zip(runs, ribbons, simple, strict=True):
            if ok:
                pieces.append(ribbon)
                rest[a:b] = False
    if rest.any():
        pieces.append(polygonal(shapely.union_all(quads[rest])))
    return pieces


def turn_cross(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """``(b - a) x (c - b)``, the turn at ``b`` of the path a, b, c (each (..., 2)) [m^2]."""
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - b[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - b[..., 0]
    )


def polygonal(geom: shapely.Geometry) -> Region:
    """The polygonal part of an overlay result, as a Polygon or MultiPolygon.

    Snap-rounding can collapse a sliver thinner than the grid into a line, so an overlay of
    polygons may return a GeometryCollection of polygons and lines; GEOS refuses such mixed
    input to the next overlay ("Overlay input is mixed-dimension"). The lines have no area.

    >>> line = shapely.LineString([(2, 0), (3, 0)])
    >>> mixed = shapely.GeometryCollection([shapely.box(0, 0, 1, 1), line])
    >>> polygonal(mixed).geom_type, float(polygonal(mixed).area)
    ('Polygon', 1.0)
    """
    if isinstance(geom, shapely.Polygon | shapely.MultiPolygon):
        return geom
    parts = shapely.get_parts(geom)
    polys = [p for p in parts if isinstance(p, shapely.Polygon) and not p.is_empty]
    polys += [q for p in parts if isinstance(p, shapely.MultiPolygon) for q in p.geoms]
    if len(polys) == 1:
        return polys[0]
    return shapely.MultiPolygon(polys)
