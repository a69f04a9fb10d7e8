"""Centre lines with bends: closed-form circles, round trips, symmetry, chord error, extensions."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from planner.model.centre_line import (
    MAX_ELEMENTS,
    ArcElement,
    CentreLine,
    Element,
    LineElement,
)
from planner.model.errors import InvalidGeometry, InvalidParameter
from planner.model.roadway import CHORD_TOL_M, Roadway

R_M, WIDTH_M = 30.0, 5.0


def _circle_point(
    start: tuple[float, float, float], radius: float, direction: str, phi: float, rho: float
) -> tuple[float, float]:
    """The point at distance ``rho`` from the centre of the arc of ``radius`` leaving ``start``,
    ``phi`` [rad] round from the start radius in the arc's own sense (hand-derived)."""
    x0, y0, h0 = start
    if direction == "left":  # centre to the left; the radius turns counter-clockwise
        cx, cy = x0 - radius * math.sin(h0), y0 + radius * math.cos(h0)
        return cx + rho * math.sin(h0 + phi), cy - rho * math.cos(h0 + phi)
    cx, cy = x0 + radius * math.sin(h0), y0 - radius * math.cos(h0)
    return cx - rho * math.sin(h0 - phi), cy + rho * math.cos(h0 - phi)


# --- validation -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: LineElement(0.0), "length_m"),
        (lambda: LineElement(math.inf), "length_m"),
        (lambda: ArcElement(-1.0, 10.0, "left"), "length_m"),
        (lambda: ArcElement(1.0, 0.0, "left"), "radius_m"),
        (lambda: ArcElement(1.0, math.nan, "right"), "radius_m"),
        (lambda: ArcElement(1.0, 10.0, "up"), "direction"),  # type: ignore[arg-type]
        (lambda: ArcElement(2 * math.pi * 10.0, 10.0, "left"), "length_m"),  # a full circle
        (lambda: CentreLine(math.nan, 0.0, 0.0, (LineElement(1.0),)), "start.x_m"),
        (lambda: CentreLine(0.0, math.inf, 0.0, (LineElement(1.0),)), "start.y_m"),
        (lambda: CentreLine(0.0, 0.0, math.nan, (LineElement(1.0),)), "heading_deg"),
        (lambda: CentreLine(0.0, 0.0, 0.0, ()), "elements"),
        (lambda: CentreLine(0.0, 0.0, 0.0, (LineElement(1.0),) * 65), "elements"),
        (lambda: CentreLine(0.0, 0.0, 0.0, (LineElement(1.0), 3.0)), "elements[1]"),  # type: ignore[arg-type]
        (lambda: CentreLine(0.0, 0.0, 0.0, LineElement(1.0)), "elements"),  # type: ignore[arg-type]
    ],
)
def test_invalid_centre_lines_name_the_field(build: object, field: str) -> None:
    with pytest.raises(InvalidParameter, match=f"centre_line.*{re.escape(field)}"):
        build()  # type: ignore[operator]


def test_element_count_cap_and_list_input() -> None:
    assert MAX_ELEMENTS == 64
    line = CentreLine(0.0, 0.0, 0.0, [LineElement(1.0)] * MAX_ELEMENTS)  # type: ignore[arg-type]
    assert isinstance(line.elements, tuple)
    assert line.length_m == pytest.approx(64.0, abs=1e-12)
    hash(line)  # frozen and hashable, like every parameter


# --- the circle in closed form ----------------------------------------------------------------


@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("start", [(0.0, 0.0, 0.0), (12.0, -7.0, 2.3), (-3.0, 40.0, -1.9)])
@pytest.mark.parametrize(
    ("phi", "offset_m"), [(0.0, 0.0), (0.3, 2.5), (0.3, -2.5), (1.2, 14.0), (2.0, -29.0)]
)
def test_arc_coordinates_in_closed_form(
    direction: str, start: tuple[float, float, float], phi: float, offset_m: float
) -> None:
    line = CentreLine(*start, (ArcElement(R_M * 2.5, R_M, direction),))  # type: ignore[arg-type]
    # d > 0 is left: toward the centre of a left bend, away from the centre of a right one
    rho = R_M - offset_m if direction == "left" else R_M + offset_m
    xy = _circle_point(start, R_M, direction, phi, rho)
    np.testing.assert_allclose(line.to_road(xy), [R_M * phi, offset_m], rtol=0, atol=1e-9)
    np.testing.assert_allclose(line.to_mine([R_M * phi, offset_m]), xy, rtol=0, atol=1e-9)
    heading = start[2] + (phi if direction == "left" else -phi)
    pose = line.pose_at(R_M * phi)
    np.testing.assert_allclose(pose[:2], _circle_point(start, R_M, direction, phi, R_M), atol=1e-9)
    assert pose[2] == pytest.approx(heading, abs=1e-12)
    assert float(line.curvature_at(R_M * phi)) == (1 if direction == "left" else -1) / R_M


def test_a_surveyed_line_in_closed_form() -> None:
    # east 10 m, a quarter circle left of radius 20 m, then north 5 m
    line = CentreLine(
        0.0, 0.0, 0.0, (LineElement(10.0), ArcElement(10 * math.pi, 20.0, "left"), LineElement(5.0))
    )
    assert line.length_m == pytest.approx(15.0 + 10 * math.pi, abs=1e-12)
    s = [0.0, 10.0, 10.0 + 5 * math.pi, 10.0 + 10 * math.pi, 15.0 + 10 * math.pi]
    expected = [
        [0.0, 0.0, 0.0],
        [10.0, 0.0, 0.0],
        [10.0 + 20.0 * math.sin(math.pi / 4), 20.0 - 20.0 * math.cos(math.pi / 4), math.pi / 4],
        [30.0, 20.0, math.pi / 2],
        [30.0, 25.0, math.pi / 2],
    ]
    np.testing.assert_allclose(line.pose_at(s), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        line.curvature_at([5.0, 10.0, 20.0, 10.0 + 10 * math.pi, 43.0, 60.0]),
        [0.0, 0.05, 0.05, 0.0, 0.0, 0.0],
        atol=0,
    )
    # a point 3 m right of the middle of the arc, and one inside the bend by the last tangent
    mid = 10.0 + 5 * math.pi
    np.testing.assert_allclose(
        line.to_road([[10.0 + 23.0 * math.sin(math.pi / 4), 20.0 - 23.0 * math.cos(math.pi / 4)]]),
        [[mid, -3.0]],
        atol=1e-12,
    )
    np.testing.assert_allclose(line.to_road([28.0, 23.0]), [13.0 + 10 * math.pi, 2.0], atol=1e-12)


# --- the straight extensions ------------------------------------------------------------------


@pytest.mark.parametrize("direction", ["left", "right"])
def test_the_line_continues_straight_behind_its_start_and_past_its_end(direction: str) -> None:
    start = (4.0, -2.0, 0.7)
    line = CentreLine(*start, (ArcElement(20.0, 25.0, direction),))  # type: ignore[arg-type]
    t0 = np.array([math.cos(0.7), math.sin(0.7)])
    n0 = np.array([-t0[1], t0[0]])
    back = np.array(start[:2]) - 8.0 * t0 + 1.5 * n0
    np.testing.assert_allclose(line.to_road(back), [-8.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(line.pose_at(-8.0), [*(back - 1.5 * n0), 0.7], atol=1e-12)
    end = line.pose_at(20.0)
    assert end[2] == pytest.approx(0.7 + (0.8 if direction == "left" else -0.8), abs=1e-12)
    te = np.array([math.cos(end[2]), math.sin(end[2])])
    ne = np.array([-te[1], te[0]])
    ahead = end[:2] + 11.0 * te - 2.0 * ne
    np.testing.assert_allclose(line.to_road(ahead), [31.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(line.pose_at(31.0), [*(end[:2] + 11.0 * te), end[2]], atol=1e-12)
    assert line.curvature_at(-8.0) == 0.0
    assert line.curvature_at(31.0) == 0.0


@given(length=st.floats(0.5, 100.0), s=st.floats(-200.0, 300.0), d=st.floats(-50.0, 50.0))
def test_a_single_line_element_is_todays_straight_roadway(
    length: float, s: float, d: float
) -> None:
    road = Roadway(1.5, -3.0, 1.1)
    line = CentreLine(1.5, -3.0, 1.1, (LineElement(length),))
    xy = road.to_mine([s, d])
    np.testing.assert_allclose(line.to_road(xy), road.to_road(xy), rtol=0, atol=1e-9)
    np.testing.assert_allclose(line.to_mine([s, d]), xy, rtol=0, atol=1e-9)
    pose = [*xy, 0.4]
    np.testing.assert_allclose(line.pose_to_road(pose), road.pose_to_road(pose), atol=1e-9)


# --- joints -----------------------------------------------------------------------------------


def _tangent_jump(line: CentreLine, s: float, eps: float = 1e-7) -> tuple[float, float]:
    """Position gap beyond the straight-line move, and heading jump, across chainage s."""
    a, b = line.pose_at([s - eps, s + eps])
    return abs(float(np.hypot(*(b[:2] - a[:2]))) - 2 * eps), abs(float(b[2] - a[2]))


def test_the_elements_join_tangent_continuous() -> None:
    elements: tuple[Element, ...] = (
        LineElement(7.0),
        ArcElement(15.0, 20.0, "right"),
        ArcElement(9.0, 40.0, "left"),
        LineElement(3.0),
        ArcElement(30.0, 25.0, "left"),
    )
    line = CentreLine(-5.0, 8.0, -0.4, elements)
    joints = np.cumsum([0.0] + [e.length_m for e in elements])
    for s in joints:
        gap, turn = _tangent_jump(line, float(s))
        assert gap < 1e-12
        assert turn <= 2e-7 / 20.0 + 1e-15  # the curvature times the window, no more
    # each element starts with the previous end heading: the end heading is the turning summed
    turning = -15.0 / 20.0 + 9.0 / 40.0 + 30.0 / 25.0
    assert line.pose_at(line.length_m)[2] == pytest.approx(-0.4 + turning, abs=1e-12)
    # and round trips hold across every joint, on both sides of the line
    sd = np.array([[s + e, d] for s in joints for e in (-1e-9, 0.0, 1e-9) for d in (-8.0, 8.0)])
    np.testing.assert_allclose(line.to_road(line.to_mine(sd)), sd, rtol=0, atol=1e-9)


# --- round trips (hypothesis) -----------------------------------------------------------------


@st.composite
def centre_lines(draw: st.DrawFn) -> CentreLine:
    """1 to 5 elements turning at most 80 deg in all: the line never comes back near itself."""
    count = draw(st.integers(1, 5))
    elements: list[Element] = []
    for _ in range(count):
        length = draw(st.floats(1.0, 60.0))
        if draw(st.booleans()):
            elements.append(LineElement(length))
        else:
            sweep = draw(st.floats(0.01, math.radians(80.0) / count))
            radius = max(length / sweep, 5.0)
            direction = draw(st.sampled_from(["left", "right"]))
            elements.append(ArcElement(sweep * radius, radius, direction))
    start = draw(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-4.0, 4.0)))
    return CentreLine(*start, tuple(elements))


fractions = arrays(np.float64, st.tuples(st.integers(1, 8), st.just(2)), elements=st.floats(0, 1))


@given(line=centre_lines(), u=fractions)
def test_to_road_inverts_to_mine_within_half_the_smallest_radius(
    line: CentreLine, u: np.ndarray
) -> None:
    reach = min(line.min_radius_m, 1e3)
    s = -20.0 + u[:, 0] * (line.length_m + 40.0)
    d = (u[:, 1] - 0.5) * reach  # |d| < min radius / 2
    sd = np.column_stack([s, d])
    np.testing.assert_allclose(line.to_road(line.to_mine(sd)), sd, rtol=0, atol=1e-7)


@given(line=centre_lines(), u=fractions)
def test_to_mine_inverts_to_road_everywhere(line: CentreLine, u: np.ndarray) -> None:
    # any point, even beyond the reach: the closest foot still maps back to the point
    x0, y0 = line.start_x_m, line.start_y_m
    span = line.length_m + 50.0
    xy = np.column_stack([x0 + (2 * u[:, 0] - 1) * span, y0 + (2 * u[:, 1] - 1) * span])
    np.testing.assert_allclose(line.to_mine(line.to_road(xy)), xy, rtol=0, atol=1e-7)


@given(line=centre_lines(), u=fractions, heading=st.floats(-20.0, 20.0))
def test_pose_round_trip_relative_to_the_tangent(
    line: CentreLine, u: np.ndarray, heading: float
) -> None:
    s = -10.0 + u[:, 0] * (line.length_m + 20.0)
    d = (u[:, 1] - 0.5) * min(line.min_radius_m, 1e3)
    road_poses = np.column_stack([s, d, np.full(len(s), heading)])
    poses = line.pose_to_mine(road_poses)
    assert np.all((poses[:, 2] > -math.pi) & (poses[:, 2] <= math.pi))
    tangent = line.pose_at(s)[:, 2]
    np.testing.assert_allclose(np.cos(poses[:, 2] - tangent - heading), 1.0, atol=1e-12)
    back = line.pose_to_road(poses)
    np.testing.assert_allclose(back[:, :2], road_poses[:, :2], rtol=0, atol=1e-7)
    assert np.all((back[:, 2] > -math.pi) & (back[:, 2] <= math.pi))
    np.testing.assert_allclose(np.cos(back[:, 2] - heading), 1.0, atol=1e-12)


def _mirrored(line: CentreLine) -> CentreLine:
    flip = {"left": "right", "right": "left"}
    elements = tuple(
        ArcElement(e.length_m, e.radius_m, flip[e.direction])  # type: ignore[arg-type]
        if isinstance(e, ArcElement)
        else e
        for e in line.elements
    )
    return CentreLine(line.start_x_m, line.start_y_m, line.heading_rad, elements)


@given(line=centre_lines(), u=fractions)
def test_a_mirrored_bend_mirrors_the_roadway_frame(line: CentreLine, u: np.ndarray) -> None:
    # reflect across the start tangent: (s, d) of the image on the mirrored line is (s, -d)
    mirror = _mirrored(line)
    x0, y0, h = line.start_x_m, line.start_y_m, line.heading_rad
    span = line.length_m + 30.0
    xy = np.column_stack([x0 + (2 * u[:, 0] - 1) * span, y0 + (2 * u[:, 1] - 1) * span])
    t = np.array([math.cos(h), math.sin(h)])
    rel = xy - [x0, y0]
    image = [x0, y0] + 2.0 * (rel @ t)[:, None] * t - rel
    sd, sd_image = line.to_road(xy), mirror.to_road(image)
    inside = np.abs(sd[:, 1]) < line.min_radius_m  # where the projection is unique
    np.testing.assert_allclose(sd_image[inside], sd[inside] * [1.0, -1.0], rtol=0, atol=1e-7)
    np.testing.assert_allclose(
        mirror.curvature_at(sd[:, 0]), -line.curvature_at(sd[:, 0]), rtol=0, atol=0
    )


# --- the projection's domain ------------------------------------------------------------------


def test_the_projection_is_unique_only_within_the_smallest_radius() -> None:
    line = CentreLine(0.0, 0.0, 0.0, (ArcElement(10 * math.pi, 10.0, "left"),))  # a half circle
    s = np.full(5, 5 * math.pi)
    d = np.array([-30.0, -9.99, 0.0, 9.0, 9.99])  # inside a left bend is d > 0, up to R
    sd = np.column_stack([s, d])
    np.testing.assert_allclose(line.to_road(line.to_mine(sd)), sd, atol=1e-9)
    # past the centre (d > R) a point is nearer another stretch: here a quarter circle's
    # forward extension, the line x = 10 heading north
    quarter = CentreLine(0.0, 0.0, 0.0, (ArcElement(5 * math.pi, 10.0, "left"),))
    beyond = quarter.to_mine([3.0, 14.0])  # 0.3 rad round, 4 m past the centre (0, 10)
    np.testing.assert_allclose(beyond, [-4 * math.sin(0.3), 10 + 4 * math.cos(0.3)], atol=1e-12)
    expected = [5 * math.pi + 4 * math.cos(0.3), 10 + 4 * math.sin(0.3)]
    np.testing.assert_allclose(quarter.to_road(beyond), expected, atol=1e-12)
    np.testing.assert_allclose(quarter.to_mine(quarter.to_road(beyond)), beyond, atol=1e-12)


def test_the_nearest_stretch_wins_where_several_feet_exist() -> None:
    # a hairpin: out along +x, a half circle of radius 10 left, back along -x 20 m above
    line = CentreLine(
        0.0,
        0.0,
        0.0,
        (LineElement(30.0), ArcElement(10 * math.pi, 10.0, "left"), LineElement(30.0)),
    )
    np.testing.assert_allclose(line.to_road([15.0, 3.0]), [15.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(line.to_road([15.0, 17.0]), [45.0 + 10 * math.pi, 3.0], atol=1e-12)


# --- offset curves and the corridor area ------------------------------------------------------


@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("offset_m", [-2.5, 0.0, 2.5])
@pytest.mark.parametrize("tol_m", [1e-2, 1e-4])
def test_offset_chords_keep_their_sagitta_within_the_tolerance(
    direction: str, offset_m: float, tol_m: float
) -> None:
    start = (3.0, 1.0, 0.2)
    line = CentreLine(*start, (ArcElement(R_M * 1.3, R_M, direction),))  # type: ignore[arg-type]
    pts = line.offset_polyline(0.0, R_M * 1.3, offset_m, tol_m)
    centre = np.array(_circle_point(start, R_M, direction, 0.0, 0.0))
    r = R_M - offset_m if direction == "left" else R_M + offset_m
    np.testing.assert_allclose(np.hypot(*(pts - centre).T), r, atol=1e-9)  # vertices on the arc
    sagitta = r - np.hypot(*((pts[1:] + pts[:-1]) / 2 - centre).T)
    assert sagitta.max() <= tol_m * (1 + 1e-9)
    assert sagitta.max() >= tol_m / 4  # and not wastefully dense


@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("theta", [1.0, math.pi / 2, 3.0])
def test_arc_corridor_area_is_the_annulus_sector_within_the_chord_bound(
    direction: str, theta: float
) -> None:
    line = CentreLine(-4.0, 9.0, 2.0, (ArcElement(R_M * theta, R_M, direction),))  # type: ignore[arg-type]
    corridor = Roadway.from_centre_line(line, WIDTH_M).corridor(0.0, R_M * theta)
    assert corridor.is_valid
    assert shapely.is_ccw(corridor.exterior)
    exact = theta / 2 * ((R_M + WIDTH_M / 2) ** 2 - (R_M - WIDTH_M / 2) ** 2)  # = theta R w
    assert exact == pytest.approx(theta * R_M * WIDTH_M, rel=1e-12)
    bound = CHORD_TOL_M * (R_M + WIDTH_M / 2) * theta  # tolerance times the outer edge
    assert abs(corridor.area - exact) <= bound
    # the chords of both edges nearly cancel: what is left is about (2/3) tol w theta
    assert corridor.area - exact == pytest.approx(-2 / 3 * CHORD_TOL_M * WIDTH_M * theta, rel=0.2)


def test_corridor_of_tangents_and_a_curve_with_the_extensions() -> None:
    elements = (LineElement(12.0), ArcElement(R_M * 0.8, R_M, "right"), LineElement(6.0))
    road = Roadway.from_centre_line(CentreLine(0.0, 0.0, 1.0, elements), WIDTH_M)
    s_lo, s_hi = -10.0, road.centre_line.length_m + 7.0  # type: ignore[union-attr]
    exact = WIDTH_M * (10.0 + 12.0 + 6.0 + 7.0) + 0.8 * R_M * WIDTH_M
    corridor = road.corridor(s_lo, s_hi)
    assert abs(corridor.area - exact) <= CHORD_TOL_M * (R_M + WIDTH_M / 2) * 0.8
    # the left side is the corridor's left half, to any depth below the radius
    left = road.left_side(s_lo, s_hi, WIDTH_M / 2)
    right = road.band(s_lo, s_hi, -WIDTH_M / 2, 0.0)
    assert left.area + right.area == pytest.approx(corridor.area, abs=1e-9)
    assert shapely.intersection(left, right).area == pytest.approx(0.0, abs=1e-9)
    # the right half of a right bend is its inner side: smaller than the outer
    assert right.area < left.area
    probe = road.to_mine([[20.0, 1.0], [20.0, -1.0]])
    assert left.contains(shapely.Point(probe[0])) and not left.contains(shapely.Point(probe[1]))


def test_an_offset_past_an_arcs_centre_is_refused() -> None:
    line = CentreLine(0.0, 0.0, 0.0, (LineElement(5.0), ArcElement(5.0, 10.0, "left")))
    with pytest.raises(InvalidGeometry, match="past the centre"):
        line.offset_polyline(0.0, 10.0, 10.0, 1e-4)
    line.offset_polyline(0.0, 10.0, -10.0, 1e-4)  # outside the bend: any offset
    line.offset_polyline(-5.0, 5.0, 12.0, 1e-4)  # not reaching the arc: fine
    with pytest.raises(InvalidParameter, match="s_hi"):
        line.offset_polyline(3.0, 3.0, 0.0, 1e-4)
    with pytest.raises(InvalidParameter, match="chord_tol_m"):
        line.offset_polyline(0.0, 3.0, 0.0, 0.0)
    with pytest.raises(InvalidParameter, match="d_hi"):
        line.band(0.0, 3.0, 1.0, 1.0, 1e-4)


def test_a_band_that_overlaps_itself_is_refused() -> None:
    # a loop: 4 rad to the left, whose forward extension crosses the roadway behind the start
    line = CentreLine(0.0, 0.0, 0.0, (ArcElement(40.0, 10.0, "left"),))
    with pytest.raises(InvalidGeometry, match="overlaps itself"):
        line.band(-40.0, 80.0, -2.0, 2.0, 1e-4)
    assert line.band(0.0, 40.0, -2.0, 2.0, 1e-4).is_valid
