"""The roadway frame: round trips, hand values and heading wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from planner.model.errors import InvalidParameter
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
