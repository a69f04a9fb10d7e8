"""The roadway frame: round trips, hand values and heading wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from planner.model.centre_line import ArcElement, CentreLine, LineElement
from planner.model.errors import InvalidGeometry, InvalidParameter
from planner.model.roadway import Roadway
from planner.model.units import wrap_angle
from tests.common import ROADWAY

coordinate_m = st.floats(-1e4, 1e4)
roadways = st.builds(
    Roadway,
    point_x_m=coordinate_m,
    point_y_m=coordinate_m,
    heading_rad=st.floats(-10.0, 10.0),
    width_m=st.floats(0.5, 20.0),
)
points = arrays(np.float64, st.tuples(st.integers(1, 5), st.just(2)), elements=coordinate_m)


@given(road=roadways, xy=points)
def test_to_mine_inverts_to_road(road: Roadway, xy: np.ndarray) -> None:
    # coordinates up to 2e4 m: rounding ~1e-11 m
    np.testing.assert_allclose(road.to_mine(road.to_road(xy)), xy, rtol=0, atol=1e-8)


@given(road=roadways, sd=points)
def test_to_road_inverts_to_mine(road: Roadway, sd: np.ndarray) -> None:
    np.testing.assert_allclose(road.to_road(road.to_mine(sd)), sd, rtol=0, atol=1e-8)


@given(road=roadways, xy=points)
def test_to_road_is_a_rigid_motion(road: Roadway, xy: np.ndarray) -> None:
    sd = road.to_road(xy)
    dist_mine = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
    dist_road = np.linalg.norm(sd[:, None, :] - sd[None, :, :], axis=-1)
    np.testing.assert_allclose(dist_road, dist_mine, rtol=0, atol=1e-8)
    if len(xy) >= 3:  # orientation kept: left stays left (no mirror)
        (a, b), (c, d) = xy[1] - xy[0], xy[2] - xy[0]
        (e, f), (g, h) = sd[1] - sd[0], sd[2] - sd[0]
        cross_mine, cross_road = a * d - b * c, e * h - f * g
        assert cross_road == pytest.approx(cross_mine, abs=1e-3)


@pytest.mark.parametrize(
    ("road", "xy", "sd"),
    [
        # default: line x = 2 along +Y; left of +Y is -X
        (ROADWAY, (0.8, 3.0), (3.0, 1.2)),
        (ROADWAY, (2.0, 0.0), (0.0, 0.0)),
        (ROADWAY, (5.0, -1.0), (-1.0, -3.0)),
        (Roadway(0.0, 0.0, 0.0), (1.0, 2.0), (1.0, 2.0)),
        (Roadway(0.0, 0.0, math.pi), (1.0, 2.0), (-1.0, -2.0)),
        (Roadway(1.0, 1.0, math.pi / 4), (2.0, 2.0), (math.sqrt(2.0), 0.0)),
        (Roadway(1.0, 1.0, math.pi / 4), (0.0, 2.0), (0.0, math.sqrt(2.0))),
    ],
)
def test_to_road_hand_values(
    road: Roadway, xy: tuple[float, float], sd: tuple[float, float]
) -> None:
    np.testing.assert_allclose(road.to_road(xy), sd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(road.to_mine(sd), xy, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("heading_deg", "relative_deg"),
    [
        (95.0, 5.0),
        (95.0 + 360.0, 5.0),
        (95.0 - 720.0, 5.0),
        (85.0, -5.0),
        (0.0, -90.0),
        (180.0 + 1e-6, 90.0 + 1e-6),
        (-89.0, -179.0),
        (-91.0, 179.0),
        (270.0, 180.0),
        (-90.0, 180.0),  # exactly -pi relative: wraps to +pi
    ],
)
def test_pose_to_road_wraps_the_relative_heading(heading_deg: float, relative_deg: float) -> None:
    s, d, th = ROADWAY.pose_to_road([0.8, 3.0, math.radians(heading_deg)])
    assert (s, d) == pytest.approx((3.0, 1.2), abs=1e-12)
    assert -math.pi < th <= math.pi
    assert th == pytest.approx(math.radians(relative_deg), abs=1e-12)


@given(road=roadways, xy=points, heading=st.floats(-100.0, 100.0))
def test_pose_round_trip_keeps_the_heading_modulo_a_turn(
    road: Roadway, xy: np.ndarray, heading: float
) -> None:
    poses = np.column_stack([xy, np.full(len(xy), heading)])
    road_poses = road.pose_to_road(poses)
    rel = road_poses[:, 2]
    assert np.all((rel > -math.pi) & (rel <= math.pi))
    np.testing.assert_allclose(np.cos(rel), math.cos(heading - road.heading_rad), atol=1e-12)
    np.testing.assert_allclose(np.sin(rel), math.sin(heading - road.heading_rad), atol=1e-12)
    back = road.pose_to_mine(road_poses)
    np.testing.assert_allclose(back[:, :2], xy, rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.cos(back[:, 2] - heading), 1.0, atol=1e-12)


def test_wrap_angle_hand_values() -> None:
    angles = np.array([0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 1.5 * math.pi, 7.0])
    expected = [0.0, math.pi, math.pi, math.pi, math.pi, -0.5 * math.pi, 7.0 - 2 * math.pi]
    np.testing.assert_allclose(wrap_angle(angles), expected, rtol=0, atol=1e-12)


def test_wrap_angle_stays_in_its_half_open_range_next_to_pi() -> None:
    # the float just above pi: np.mod rounds 2 pi - ulp up to 2 pi, which gave -pi
    assert wrap_angle(np.nextafter(math.pi, 4.0)) == pytest.approx(math.pi, abs=1e-15)
    assert wrap_angle(np.nextafter(-math.pi, -4.0)) == pytest.approx(math.pi, abs=1e-15)


def test_corridor_and_left_side_in_the_mine_frame() -> None:
    corridor = ROADWAY.corridor(-3.0, 7.0)
    assert corridor.area == pytest.approx(5.0 * 10.0, rel=1e-12)
    # the line x = 2, |d| <= 2.5 is -0.5 <= x <= 4.5; s from -3 to 7 is y from -3 to 7
    assert corridor.bounds == pytest.approx((-0.5, -3.0, 4.5, 7.0), abs=1e-12)
    left = ROADWAY.left_side(-3.0, 7.0, 4.0)
    assert left.bounds == pytest.approx((-2.0, -3.0, 2.0, 7.0), abs=1e-12)  # left of +Y is -X
    assert left.contains(shapely.Point(0.8, 3.0))
    assert not left.contains(shapely.Point(3.2, 3.0))


def test_roadway_rejects_a_non_positive_width() -> None:
    with pytest.raises(InvalidParameter, match="width_m"):
        Roadway(width_m=0.0)


# --- roadways with bends (planner/model/centre_line.py) ---------------------------------------

BENT = Roadway.from_centre_line(
    CentreLine(2.0, 0.0, math.pi / 2, (LineElement(10.0), ArcElement(30.0, 30.0, "right"))), 5.0
)
"""The default roadway, bending right by 1 rad (radius 30 m) after 10 m."""

boxes = st.tuples(
    st.floats(-50.0, 50.0), st.floats(0.1, 80.0), st.floats(-20.0, 20.0), st.floats(0.1, 20.0)
)


@given(road=roadways, box=boxes)
def test_a_straight_band_is_todays_rectangle_bit_for_bit(
    road: Roadway, box: tuple[float, float, float, float]
) -> None:
    s_lo, ds, d_lo, dd = box
    s_hi, d_hi = s_lo + ds, d_lo + dd
    ring = np.array([[s_lo, d_lo], [s_hi, d_lo], [s_hi, d_hi], [s_lo, d_hi]])
    before = shapely.Polygon(road.to_mine(ring))  # what geometry._band and corridor built
    assert shapely.equals_exact(road.band(s_lo, s_hi, d_lo, d_hi), before, tolerance=0.0)
    hw = road.half_width_m
    today = shapely.Polygon(road.to_mine([[s_lo, -hw], [s_hi, -hw], [s_hi, hw], [s_lo, hw]]))
    assert shapely.equals_exact(road.corridor(s_lo, s_hi), today, tolerance=0.0)
    np.testing.assert_array_equal(road.tangent_heading_at([s_lo, s_hi]), road.heading_rad)
    np.testing.assert_array_equal(road.curvature_at([s_lo, s_hi]), 0.0)


@given(road=roadways, xy=points, heading=st.floats(-10.0, 10.0))
def test_one_line_element_gives_todays_roadway_frame(
    road: Roadway, xy: np.ndarray, heading: float
) -> None:
    line = CentreLine(road.point_x_m, road.point_y_m, road.heading_rad, (LineElement(7.0),))
    bent = Roadway.from_centre_line(line, road.width_m)
    np.testing.assert_allclose(bent.to_road(xy), road.to_road(xy), rtol=0, atol=1e-8)
    poses = np.column_stack([xy, np.full(len(xy), heading)])
    np.testing.assert_allclose(bent.pose_to_road(poses), road.pose_to_road(poses), atol=1e-8)
    sd = road.to_road(xy)
    np.testing.assert_allclose(bent.to_mine(sd), road.to_mine(sd), rtol=0, atol=1e-8)
    s_lo, s_hi = float(sd[:, 0].min()) - 1.0, float(sd[:, 0].max()) + 1.0
    assert bent.corridor(s_lo, s_hi).area == pytest.approx(road.corridor(s_lo, s_hi).area, rel=1e-9)


def test_a_bent_roadway_goes_through_its_centre_line() -> None:
    # on the first tangent the default roadway's numbers; then the right bend of radius 30 m
    np.testing.assert_allclose(BENT.to_road([0.8, 3.0]), [3.0, 1.2], atol=1e-12)
    # centre of the bend: (32, 10); a point 2 m outside (left of) the arc, 0.5 rad round
    xy = [32.0 - 32.0 * math.cos(0.5), 10.0 + 32.0 * math.sin(0.5)]
    np.testing.assert_allclose(BENT.to_road(xy), [25.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(BENT.to_mine([25.0, 2.0]), xy, atol=1e-12)
    assert BENT.tangent_heading_at(25.0) == pytest.approx(math.pi / 2 - 0.5, abs=1e-12)
    assert BENT.curvature_at(25.0) == pytest.approx(-1 / 30.0, abs=1e-15)
    assert BENT.curvature_at(5.0) == 0.0
    # a pose heading along the tangent there, turned 0.1 rad left
    s, d, rel = BENT.pose_to_road([*xy, math.pi / 2 - 0.4])
    assert (s, d, rel) == pytest.approx((25.0, 2.0, 0.1), abs=1e-12)
    back = BENT.pose_to_mine([25.0, 2.0, 0.1])
    np.testing.assert_allclose(back, [*xy, math.pi / 2 - 0.4], atol=1e-12)
    # the wrapped relative heading: the tangent's reverse is +pi, never -pi
    assert BENT.pose_to_road([*xy, -math.pi / 2 - 0.5])[2] == pytest.approx(math.pi, abs=1e-12)
    corridor = BENT.corridor(-5.0, 45.0)
    assert abs(corridor.area - 5.0 * 5.0 - 5.0 * 10.0 - 5.0 * 30.0 - 5.0 * 5.0) <= 32.5 * 1e-4
    assert BENT.left_side(-5.0, 45.0, 2.5).area > BENT.band(-5.0, 45.0, -2.5, 0.0).area


def test_the_straight_only_vectors_refuse_a_bent_roadway() -> None:
    np.testing.assert_allclose(ROADWAY.direction, [0.0, 1.0], atol=1e-16)
    np.testing.assert_allclose(ROADWAY.normal, [-1.0, 0.0], atol=1e-16)
    with pytest.raises(InvalidGeometry, match="tangent_heading_at"):
        _ = BENT.direction
    with pytest.raises(InvalidGeometry, match="tangent_heading_at"):
        _ = BENT.normal
    assert BENT.heading_rad == math.pi / 2  # the first tangent's heading, at s = 0


def test_a_bent_roadway_checks_its_centre_line() -> None:
    line = CentreLine(0.0, 0.0, 0.0, (ArcElement(10.0, 2.0, "left"),))
    with pytest.raises(InvalidParameter, match=r"roadway\.centre_line\.start"):
        Roadway(centre_line=line)  # the default point (2, 0) is not the line's start
    with pytest.raises(InvalidParameter, match=r"roadway\.width_m.*smallest radius"):
        Roadway.from_centre_line(line, 4.0)
    assert Roadway.from_centre_line(line, 3.9).centre_line is line
    with pytest.raises(InvalidParameter, match=r"roadway\.centre_line"):
        Roadway(centre_line="x = 2")  # type: ignore[arg-type]
    assert hash(BENT) == hash(Roadway.from_centre_line(BENT.centre_line, 5.0))  # type: ignore[arg-type]
