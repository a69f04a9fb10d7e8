"""Exact swept-area geometry against hand-derived areas and independent constructions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import example, given, settings
from hypothesis import strategies as st

from planner.model.errors import InvalidParameter
from planner.model.plan import AreaMetrics
from planner.model.roadway import Roadway
from planner.model.vehicle import Vehicle
from planner.planning.geometry import (
    DEFAULT_SAMPLES_PER_STEP,
    area_metrics,
    footprints,
    score,
    swept_region,
)
from tests.common import ROADWAY, VEHICLE, WORKED_EXAMPLE_START

L, W, A = VEHICLE.length_m, VEHICLE.width_m, VEHICLE.reference_from_front_m  # 10, 2.8, 5 m
TURN = math.radians(3.0)  # default max turn [rad/step]
STEP = 0.8  # default max step [m/step]


def rectangle(pose: tuple[float, float, float], vehicle: Vehicle = VEHICLE) -> np.ndarray:
    """Corners (4, 2) of the body at ``pose``, from the body-frame box (independent of planner)."""
    x, y, th = pose
    a, b, h = vehicle.reference_from_front_m, vehicle.rear_from_reference_m, vehicle.width_m / 2
    body = np.array([[a, h], [-b, h], [-b, -h], [a, -h]])
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    return body @ rot.T + np.array([x, y])


def outside(a: shapely.Geometry, b: shapely.Geometry) -> float:
    """Area of ``a`` outside ``b`` [m^2], snap-rounded on a 2^-40 m grid (~1e-12 m): GEOS 3.14's
    floating-point overlay returned 28 m^2 for a rectangle against a region that contains it."""
    return float(shapely.difference(a, b, grid_size=2.0**-40).area)


SNAPPED_TOL_M2 = 1e-6
"""The area metrics' overlays snap-round on a ~0.93 nm grid: each vertex moves by under 0.7 nm, an
area by under that times the perimeter (< 200 m in these scenes), 1.4e-7 m^2."""


def assert_areas(m: AreaMetrics, swept: float, derived: float, left: float, right: float) -> None:
    # the swept region is an exact union of the same rectangles: only rounding, 1e-9 relative
    assert m.swept_area_m2 == pytest.approx(swept, rel=1e-9)
    assert m.derived_area_m2 == pytest.approx(derived, abs=SNAPPED_TOL_M2)
    assert m.overcut_left_m2 == pytest.approx(left, abs=SNAPPED_TOL_M2)
    assert m.overcut_right_m2 == pytest.approx(right, abs=SNAPPED_TOL_M2)


# --- footprints ---------------------------------------------------------------------------------


def test_footprints_are_the_body_rectangles() -> None:
    poses = np.array([[0.8, 0.0, math.radians(95.0)], [-3.0, 7.0, -2.0], [1e3, -1e3, 0.0]])
    fps = footprints(poses, VEHICLE)
    assert fps.shape == (3,)
    for fp, pose in zip(fps, poses, strict=True):
        assert fp.is_valid
        assert fp.area == pytest.approx(L * W, rel=1e-12)
        ring = np.asarray(fp.exterior.coords)
        np.testing.assert_allclose(ring[:4], rectangle(tuple(pose)), rtol=0, atol=1e-9)


def test_footprints_reject_a_single_pose_without_the_batch_axis() -> None:
    with pytest.raises(InvalidParameter, match="poses"):
        footprints([0.0, 0.0, 0.0], VEHICLE)


# --- straight translation: L*W + W*D ------------------------------------------------------------


@pytest.mark.parametrize("heading_deg", [0.0, 95.0, 200.0, -33.0])
@pytest.mark.parametrize(("distance_m", "steps"), [(0.8, 1), (5.0, 7), (12.0, 15)])
@pytest.mark.parametrize("samples", [1, DEFAULT_SAMPLES_PER_STEP, 5])
def test_straight_translation_sweeps_a_longer_rectangle(
    heading_deg: float, distance_m: float, steps: int, samples: int
) -> None:
    start = (0.8, -2.0, math.radians(heading_deg))
    v = np.full(steps, distance_m / steps)
    region = swept_region(start, v, np.zeros(steps), VEHICLE, samples)
    assert region.area == pytest.approx(L * W + W * distance_m, rel=1e-9)


def test_no_steps_sweeps_the_start_footprint() -> None:
    start = WORKED_EXAMPLE_START.as_tuple()
    region = swept_region(start, [], [], VEHICLE)
    assert region.area == pytest.approx(L * W, rel=1e-12)
    ring = np.asarray(region.exterior.coords)
    np.testing.assert_allclose(ring[:4], rectangle(start), rtol=0, atol=1e-12)
    m = area_metrics(region, start, ROADWAY, VEHICLE)
    assert_areas(m, swept=L * W, derived=0.0, left=0.0, right=0.0)


# --- pure rotation about P ----------------------------------------------------------------------
# Rotating a convex body about an interior point P by phi. In polar coordinates about P the body
# reaches rho(psi) and the swept region reaches max over t in [0, phi] of rho(psi - t). Along each
# edge rho = dist/cos(psi - psi_foot) is largest at the edge's ends, so that maximum is attained
# at t = 0 (start body), t = phi (end body), or at a corner direction inside the window. Hence
#     swept = start rectangle U end rectangle U the four sectors {r <= r_i, psi in [alpha_i,
#     alpha_i + phi]} swept by the corners (radius r_i, direction alpha_i about P),
# exactly. The oracle below builds that union with 20 000-vertex arcs (under-estimate
# r^2 phi dpsi^2 / 12 < 1e-7 m^2 per sector).
#
# The implementation's region lies inside the true one (footprints, and triangles P c_j c_{j+1}
# inscribed in the sectors); it misses only the circular segments between each corner's arc and
# its chords: per corner, N segments of (r_i^2 / 2)(delta - sin delta), delta = phi / N, with N the
# number of sub-steps. That sum is the tolerance; without the quads the error is first order in
# delta and far above it.

ORACLE_ARC_VERTICES = 20_000


def rotation_oracle(
    start: tuple[float, float, float], phi: float, vehicle: Vehicle = VEHICLE
) -> shapely.Geometry:
    x, y, th = start
    corners = rectangle(start, vehicle)
    pieces = [shapely.Polygon(corners), shapely.Polygon(rectangle((x, y, th + phi), vehicle))]
    for cx, cy in corners:
        r, alpha = math.hypot(cx - x, cy - y), math.atan2(cy - y, cx - x)
        t = alpha + np.linspace(0.0, phi, ORACLE_ARC_VERTICES)
        arc = np.column_stack([x + r * np.cos(t), y + r * np.sin(t)])
        pieces.append(shapely.Polygon(np.vstack([[x, y], arc])))
    return shapely.union_all(pieces)


def chord_deficit(phi: float, sub_steps: int, vehicle: Vehicle = VEHICLE) -> float:
    """Sum over the corners of the circular segments under their chords [m^2]."""
    delta = abs(phi) / sub_steps
    radii_sq = np.sum(rectangle((0.0, 0.0, 0.0), vehicle) ** 2, axis=1)
    return float(np.sum(radii_sq / 2.0 * (delta - math.sin(delta)) * sub_steps))


@pytest.mark.parametrize(
    ("phi_deg", "steps", "samples", "vehicle"),
    [
        (3.0, 1, DEFAULT_SAMPLES_PER_STEP, VEHICLE),
        (3.0, 1, 1, VEHICLE),
        (30.0, 10, DEFAULT_SAMPLES_PER_STEP, VEHICLE),
        (-45.0, 15, 3, VEHICLE),
        (90.0, 1, 8, VEHICLE),
        (200.0, 40, 2, VEHICLE),
        (40.0, 8, DEFAULT_SAMPLES_PER_STEP, Vehicle(reference_from_front_m=3.0)),
    ],
)
def test_pure_rotation_matches_start_end_and_corner_sectors(
    phi_deg: float, steps: int, samples: int, vehicle: Vehicle
) -> None:
    start = (0.8, 0.0, math.radians(95.0))
    phi = math.radians(phi_deg)
    region = swept_region(start, np.zeros(steps), np.full(steps, phi / steps), vehicle, samples)
    oracle = rotation_oracle(start, phi, vehicle)
    missing = oracle.area - region.area
    bound = chord_deficit(phi, steps * samples, vehicle)
    assert -1e-7 <= missing <= bound + 1e-7
    # nothing outside the true region (a convex hull of consecutive footprints would be)
    assert outside(region, oracle) < 1e-7


@pytest.mark.parametrize(
    ("v", "omega"),
    [
        ([0.0, 1.4e-45, 0.0], [0.125, 0.0, 0.125]),  # a denormal creep between two turns
        ([0.0, 1e-15, 1e-300, 0.0], [0.125, 1e-300, 0.0, 0.125]),
        ([1e-12, 1e-12], [0.125, 0.125]),
    ],
)
def test_turns_with_creeping_steps_match_the_pure_rotation(
    v: list[float], omega: list[float]
) -> None:
    # GEOS 3.14's floating-point overlay got such near-coincident footprints wrong (lost half the
    # corner fans); these paths are unioned with snap-rounding. Start at y = 0, where a creep of
    # 1e-45 m is not absorbed by rounding.
    start = (2.0, 0.0, 0.0)
    region = swept_region(start, v, omega, VEHICLE, DEFAULT_SAMPLES_PER_STEP)
    oracle = rotation_oracle(start, 0.25)
    missing = oracle.area - region.area
    turning = sum(1 for w in omega if abs(w) > 1e-3) * DEFAULT_SAMPLES_PER_STEP
    assert -1e-6 <= missing <= chord_deficit(0.25, turning) + 1e-6
    assert outside(region, oracle) < 1e-6


def test_a_creep_of_a_femtometre_sweeps_one_footprint() -> None:
    # floating-point union of the two footprints 1e-15 m apart once gave 56 m^2
    region = swept_region((-1.0075738018961031, 0.0, math.pi / 2), [1e-15], [0.0], VEHICLE, 1)
    assert region.area == pytest.approx(L * W, abs=1e-7)


def test_full_turn_about_p_sweeps_the_disc_of_the_far_corners() -> None:
    start = (0.8, 0.0, math.radians(95.0))
    steps, samples = 120, DEFAULT_SAMPLES_PER_STEP
    region = swept_region(
        start, np.zeros(steps), np.full(steps, 2 * math.pi / steps), VEHICLE, samples
    )
    disc = math.pi * (A**2 + (W / 2) ** 2)  # every corner is sqrt(5^2 + 1.4^2) m from P
    missing = disc - region.area
    assert -1e-9 <= missing <= chord_deficit(2 * math.pi, steps * samples) + 1e-9


def test_rotation_oracle_agrees_with_a_dense_union_of_rotated_rectangles() -> None:
    # Checks the oracle's derivation: 3000 rotated rectangles leave first-order scallops of about
    # r^2 phi^2 / 3000 ~ 0.002 m^2 on ~40 m^2, so they lie inside it within 1e-3 relative.
    start = (0.8, 0.0, math.radians(95.0))
    phi = math.radians(30.0)
    rects = [rectangle((0.8, 0.0, start[2] + t)) for t in np.linspace(0.0, phi, 3000)]
    dense = shapely.union_all(shapely.polygons(np.array(rects)))
    oracle = rotation_oracle(start, phi)
    assert dense.area <= oracle.area + 1e-7
    assert dense.area == pytest.approx(oracle.area, rel=1e-3)


# --- a body half outside the corridor -----------------------------------------------------------


@pytest.mark.parametrize("distance_m", [0.8, 6.0, 80.0])
def test_translation_along_the_left_edge_overcuts_the_outer_half(distance_m: float) -> None:
    # P on the left edge d = +2.5 (x = -0.5 on the default line x = 2), heading along the line:
    # the body spans d in [1.1, 3.9]; its outer half (1.4 m) sweeps a strip of 1.4 * (L + D)
    # outside, of which 1.4 * L is the start footprint's.
    steps = max(1, round(distance_m / STEP))
    v = np.full(steps, distance_m / steps)
    _, m = score((-0.5, -40.0, math.pi / 2), v, np.zeros(steps), VEHICLE, ROADWAY)
    strip_m2 = 1.4 * distance_m
    assert_areas(m, swept=L * W + W * distance_m, derived=strip_m2, left=strip_m2, right=0.0)


@pytest.mark.parametrize(
    ("road", "d_m", "outside_width_m", "side"),
    [
        (ROADWAY, -2.5, 1.4, "right"),
        (ROADWAY, 3.2, 2.1, "left"),  # body d in [1.8, 4.6]: 2.1 m beyond 2.5
        (Roadway(5.0, -3.0, math.radians(30.0)), -3.2, 2.1, "right"),
        (Roadway(-7.0, 2.0, math.radians(-120.0), width_m=4.0), 2.0, 1.4, "left"),
    ],
)
def test_translation_partly_outside_any_roadway(
    road: Roadway, d_m: float, outside_width_m: float, side: str
) -> None:
    distance_m = 6.0
    start = tuple(road.pose_to_mine([-2.0, d_m, 0.0]))
    _, m = score(start, np.full(8, distance_m / 8), np.zeros(8), VEHICLE, road)
    strip_m2 = outside_width_m * distance_m
    left, right = (strip_m2, 0.0) if side == "left" else (0.0, strip_m2)
    assert_areas(m, swept=L * W + W * distance_m, derived=strip_m2, left=left, right=right)


# --- the left/right sign convention -------------------------------------------------------------


def test_overcut_sides_follow_the_line_direction_not_the_mine_axes() -> None:
    # The same mine-frame path is left of a line heading +Y and right of the line heading -Y.
    start = (-0.5, 0.0, math.pi / 2)
    region = swept_region(start, [2.0], [0.0], VEHICLE)
    north = area_metrics(region, start, Roadway(2.0, 0.0, math.pi / 2), VEHICLE)
    south = area_metrics(region, start, Roadway(2.0, 0.0, -math.pi / 2), VEHICLE)
    assert north.overcut_left_m2 == pytest.approx(2.8, abs=SNAPPED_TOL_M2)
    assert north.overcut_right_m2 == pytest.approx(0.0, abs=SNAPPED_TOL_M2)
    assert south.overcut_right_m2 == pytest.approx(2.8, abs=SNAPPED_TOL_M2)
    assert south.overcut_left_m2 == pytest.approx(0.0, abs=SNAPPED_TOL_M2)


def test_turning_in_place_on_the_line_overcuts_both_sides_symmetrically() -> None:
    # P centred (a = L/2) on the line, turning left 20 deg: the front swings left (front-left
    # corner reaches d = 5 sin 20 + 1.4 cos 20 = 3.03 > 2.5), the rear swings right; the scene
    # is symmetric under a half turn about P, which swaps the sides.
    start = tuple(ROADWAY.pose_to_mine([4.0, 0.0, 0.0]))
    _, m = score(start, np.zeros(5), np.full(5, math.radians(4.0)), VEHICLE, ROADWAY)
    assert m.overcut_left_m2 > 0.05
    assert m.overcut_left_m2 == pytest.approx(m.overcut_right_m2, abs=SNAPPED_TOL_M2)
    assert m.overcut_left_m2 + m.overcut_right_m2 == pytest.approx(
        m.derived_area_m2, abs=SNAPPED_TOL_M2
    )


def test_a_long_rear_swings_out_on_the_right_in_a_left_turn() -> None:
    # a = 3 m: the rear is 7 m behind P. Turning left 40 deg in place, the rear-right corner
    # reaches d = -(7 sin 40 + 1.4 cos 40) = -5.57 m, the front-left only 3 sin 40 + 1.4 cos 40 =
    # 3.00 m.
    vehicle = Vehicle(reference_from_front_m=3.0)
    start = tuple(ROADWAY.pose_to_mine([4.0, 0.0, 0.0]))
    _, m = score(start, np.zeros(10), np.full(10, math.radians(4.0)), vehicle, ROADWAY)
    assert m.overcut_right_m2 > 10 * m.overcut_left_m2 > 0.0


# --- properties ---------------------------------------------------------------------------------

plans = st.integers(1, 8).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(0.0, STEP), min_size=n, max_size=n),
        st.lists(st.floats(-3 * TURN, 3 * TURN), min_size=n, max_size=n),
    )
)
road_starts = st.tuples(st.floats(-5.0, 5.0), st.floats(-3.0, 3.0), st.floats(-0.3, 0.3))


@settings(deadline=None, max_examples=60)
@example(  # a bow-tie strip that GEOS 3.14.1 once unioned 0.0024 m^2 short in one frame only
    plan=([0.125, 0.0], [0.125, 0.0]), road_start=(0.0, 1.0, 0.0), angle=1.0, shift=(0.0, 0.0)
)
@given(
    plan=plans,
    road_start=road_starts,
    angle=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
)
def test_metrics_are_invariant_under_a_rigid_motion_of_the_scene(
    plan: tuple[list[float], list[float]],
    road_start: tuple[float, float, float],
    angle: float,
    shift: tuple[float, float],
) -> None:
    v, omega = plan
    start = ROADWAY.pose_to_mine(road_start)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    point = rot @ [ROADWAY.point_x_m, ROADWAY.point_y_m] + shift
    moved_road = Roadway(float(point[0]), float(point[1]), ROADWAY.heading_rad + angle)
    moved_start = np.r_[rot @ start[:2] + shift, start[2] + angle]
    _, here = score(start, v, omega, VEHICLE, ROADWAY)
    _, there = score(moved_start, v, omega, VEHICLE, moved_road)
    # the same polygons up to rounding (~1e-13 m at 1e3 m) and the ~1 nm snapping: SNAPPED_TOL_M2
    for name in ("swept_area_m2", "derived_area_m2", "overcut_left_m2", "overcut_right_m2"):
        assert getattr(there, name) == pytest.approx(getattr(here, name), abs=SNAPPED_TOL_M2), name
    assert here.overcut_left_m2 + here.overcut_right_m2 == pytest.approx(
        here.derived_area_m2, abs=SNAPPED_TOL_M2
    )


@settings(deadline=None, max_examples=60)
@given(
    plan=st.integers(1, 6).flatmap(
        lambda n: st.tuples(
            st.lists(st.floats(0.0, 2.0), min_size=n, max_size=n),
            st.lists(st.floats(-0.5, 0.5), min_size=n, max_size=n),
        )
    ),
    start=st.tuples(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0), st.floats(-4.0, 4.0)),
    samples=st.integers(1, 4),
)
def test_swept_region_covers_every_footprint_of_the_path(
    plan: tuple[list[float], list[float]], start: tuple[float, float, float], samples: int
) -> None:
    v, omega = plan
    region = swept_region(start, v, omega, VEHICLE, samples)
    assert region.is_valid
    # Paths creeping by under 1 um are unioned on a ~1 nm grid: vertices move by up to 0.5 nm,
    # the area by up to the perimeter (< 100 m here) times that. 1e-7 m^2 covers it.
    slack = 1e-7
    assert region.area >= L * W - slack
    ends = [start]
    for vk, wk in zip(v, omega, strict=True):  # step ends by the closed-form arc
        x, y, th = ends[-1]
        half = wk / 2
        chord = vk * (math.sin(half) / half if half else 1.0)
        ends.append((x + chord * math.cos(th + wk / 2), y + chord * math.sin(th + wk / 2), th + wk))
    for pose in ends:
        assert outside(shapely.Polygon(rectangle(pose)), region) < slack


@pytest.mark.parametrize(
    "omega",
    [
        np.full(15, TURN),
        np.full(15, -TURN),
        np.r_[np.full(7, -TURN), 0.0, np.full(7, TURN)],
        np.linspace(-TURN, TURN, 15),
    ],
    ids=["left", "right", "s-curve", "ramp"],
)
def test_area_converges_at_the_default_sample_count(omega: np.ndarray) -> None:
    start = WORKED_EXAMPLE_START.as_tuple()
    v = np.full(15, STEP)
    _, coarse = score(start, v, omega, VEHICLE, ROADWAY, DEFAULT_SAMPLES_PER_STEP)
    _, fine = score(start, v, omega, VEHICLE, ROADWAY, 4 * DEFAULT_SAMPLES_PER_STEP)
    assert coarse.swept_area_m2 == pytest.approx(fine.swept_area_m2, rel=1e-3)
    # the derived region is part of the swept one: its change is part of the swept change
    assert abs(coarse.derived_area_m2 - fine.derived_area_m2) < 1e-3 * fine.swept_area_m2
    assert coarse.swept_area_m2 <= fine.swept_area_m2  # denser sampling only fills scallops


# --- input checks -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("v", "omega", "samples", "field"),
    [
        ([0.8, 0.8], [0.0], 2, "controls"),
        ([[0.8]], [[0.0]], 2, "controls"),
        ([math.nan], [0.0], 2, "controls"),
        ([0.8], [0.0], 0, "samples_per_step"),
        ([0.8], [0.0], 2.0, "samples_per_step"),
    ],
)
def test_swept_region_rejects_malformed_input(
    v: list[float], omega: list[float], samples: int, field: str
) -> None:
    with pytest.raises(InvalidParameter, match=field):
        swept_region((0.0, 0.0, 0.0), v, omega, VEHICLE, samples)


# --- near-degenerate controls (issue 9: "Overlay input is mixed-dimension") ---------------------

MIN_STEP = 0.2  # default min step [m/step]
_DEGENERATE_TURNS = st.one_of(
    st.sampled_from([0.0, 1e-10, -1e-10, 1e-10 * (1 + 1e-9), 1e-13, TURN, -TURN]),
    st.floats(-1e-9, 1e-9),
    st.floats(-TURN, TURN),
)
_DEGENERATE_STEPS = st.one_of(
    st.sampled_from([MIN_STEP, MIN_STEP * (1 + 1e-12), MIN_STEP + 1e-9, STEP]),
    st.floats(MIN_STEP, STEP),
)


def dense_reference(start: tuple[float, float, float], v: list[float], omega: list[float]) -> float:
    """Area [m^2] of the union of the body rectangles at 40 sub-poses per step (closed-form
    arcs, independent of planner/): it misses only the scallops beside each corner's path."""
    poses = [start]
    x, y, th = start
    for vk, wk in zip(v, omega, strict=True):
        for j in range(1, 41):
            f = j / 40
            half = wk * f / 2
            chord = vk * f * (math.sin(half) / half if half else 1.0)
            poses.append(
                (x + chord * math.cos(th + half), y + chord * math.sin(th + half), th + wk * f)
            )
        x, y, th = poses[-1]
    rects = shapely.polygons([rectangle(p) for p in poses])
    return float(shapely.union_all(rects, grid_size=2.0**-30).area)


@settings(max_examples=60, deadline=None)
@example(  # the repro: 0.9 m off the line, turns of 1e-10 rad mixed with 3 deg turns
    steps=[
        (0.2, TURN),
        (0.8, 1e-10 * (1 + 1e-9)),
        (0.8, 1e-10),
        (0.2, 0.0),
        (0.5, -1e-10),
        (0.2, TURN),
        (0.8, 0.0),
        (0.5, -1e-10),
        (0.2, TURN),
        (0.5, -TURN),
        (0.2, TURN),
        (0.2, 1e-10),
        (0.5, 1e-10),
        (0.8, 0.0),
        (0.8, -TURN),
    ],
    offset=(-0.9, 97.2),
    repeat=1,
)
@given(
    steps=st.lists(st.tuples(_DEGENERATE_STEPS, _DEGENERATE_TURNS), min_size=1, max_size=8),
    offset=st.tuples(st.sampled_from([-0.9, 0.9, -1.2, 1.5]), st.floats(82.0, 98.0)),
    repeat=st.integers(1, 3),
)
def test_geometry_is_total_over_near_degenerate_controls(
    steps: list[tuple[float, float]], offset: tuple[float, float], repeat: int
) -> None:
    """Tiny turns, repeated identical steps and minimum steps score finitely and correctly."""
    d, heading_deg = offset
    start = (ROADWAY.point_x_m - d, 0.0, math.radians(heading_deg))  # line x = 2: left is -x
    v = [s for s, _ in steps] * repeat
    omega = [w for _, w in steps] * repeat
    _, m = score(start, v, omega, VEHICLE, ROADWAY)
    values = (m.swept_area_m2, m.derived_area_m2, m.overcut_left_m2, m.overcut_right_m2)
    assert all(math.isfinite(a) and a >= 0.0 for a in values)
    assert m.swept_area_m2 >= L * W - 1e-7  # the snap-rounding slack of the test above
    assert m.overcut_left_m2 + m.overcut_right_m2 == pytest.approx(m.derived_area_m2, abs=1e-6)
    if len(v) <= 8:  # the dense union costs ~40x the score: only on short paths
        reference = dense_reference(start, v, omega)
        # the dense rectangles miss scallops of ~1e-3 relative at 40 per step; the score's quads
        # fill them, so it is at least the reference and at most that error above it
        assert reference - 1e-6 <= m.swept_area_m2 <= reference * (1 + 2e-3) + 1e-6


# --- the region's construction against the plain union of its definition ------------------------


def plain_union(
    start: tuple[float, float, float], v: list[float], omega: list[float]
) -> shapely.Geometry:
    """The swept region by its definition alone (docs/model.md, "Excavation area"), built
    without ``swept_region``'s shortcuts: the union of every footprint at the sub-poses and of
    every corner's quad ``c_j c_j+1 P_j+1 P_j`` (a bow-tie made valid), in one overlay, on
    closed-form arcs (independent of planner/)."""
    m = DEFAULT_SAMPLES_PER_STEP
    poses = [start]
    x, y, th = start
    for vk, wk in zip(v, omega, strict=True):
        for j in range(1, m + 1):
            half = wk * j / m / 2
            chord = vk * j / m * (math.sin(half) / half if half else 1.0)
            poses.append(
                (x + chord * math.cos(th + half), y + chord * math.sin(th + half), th + wk * j / m)
            )
        x, y, th = poses[-1]
    rects = [rectangle(p) for p in poses]
    pieces = [shapely.Polygon(r) for r in rects]
    for j in range(len(poses) - 1):
        for i in range(4):
            quad = shapely.Polygon([rects[j][i], rects[j + 1][i], poses[j + 1][:2], poses[j][:2]])
            pieces.append(quad if quad.is_valid else shapely.make_valid(quad))
    return shapely.union_all(shapely.get_parts(shapely.GeometryCollection(pieces)))


@settings(deadline=None, max_examples=60)
@example(steps=[(STEP, 0.0)] * 6 + [(STEP, TURN)] * 4, start=(0.3, -2.0, 1.4))  # straight runs
@example(steps=[(MIN_STEP, TURN)] * 8 + [(MIN_STEP, -TURN)] * 8, start=(0.0, 0.0, 0.0))
@given(
    steps=st.lists(
        st.tuples(st.floats(MIN_STEP, STEP), st.one_of(st.just(0.0), st.floats(-TURN, TURN))),
        min_size=1,
        max_size=20,
    ),
    start=st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), st.floats(-4.0, 4.0)),
)
def test_swept_region_is_the_plain_union_of_its_footprints_and_quads(
    steps: list[tuple[float, float]], start: tuple[float, float, float]
) -> None:
    """The ribbons standing for runs of quads, the rectangles standing for straight runs of
    footprints and the dropped quads change the region by rounding only."""
    v = [s for s, _ in steps]
    omega = [w for _, w in steps]
    region = swept_region(start, v, omega, VEHICLE)
    reference = plain_union(start, v, omega)
    assert region.is_valid
    assert region.area == pytest.approx(reference.area, rel=1e-12, abs=1e-9)
    assert outside(region, reference) < 1e-9
    assert outside(reference, region) < 1e-9
