"""Headings and bearings (``planner.model.units``): the mine frame has x east and y north
(docs/model.md), a heading turns counter-clockwise from +x, a bearing clockwise from north."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from planner.model.units import bearing_from_heading_deg, heading_from_bearing_deg

HAND = [
    # (heading [deg], bearing [deg]): read off a compass rose with north up and east right
    (90.0, 0.0),  # north
    (0.0, 90.0),  # east
    (180.0, 270.0),  # west
    (-90.0, 180.0),  # south
    (45.0, 45.0),  # north-east: the one direction both measure alike
    (135.0, 315.0),  # north-west
    (95.0, 355.0),  # the worked example's start: 5 deg west of north
]


@pytest.mark.parametrize(("heading", "bearing"), HAND)
def test_hand_derived_directions(heading: float, bearing: float) -> None:
    assert bearing_from_heading_deg(heading) == bearing
    assert heading_from_bearing_deg(bearing) == heading


def _unit(deg_ccw_from_east: float) -> tuple[float, float]:
    a = math.radians(deg_ccw_from_east)
    return math.cos(a), math.sin(a)


@given(st.floats(-3600.0, 3600.0))
def test_the_same_direction_on_the_ground(heading: float) -> None:
    """A second method: the bearing's unit vector (east = sin b, north = cos b) is the heading's
    (cos h, sin h)."""
    b = math.radians(bearing_from_heading_deg(heading))
    east, north = _unit(heading)
    assert math.sin(b) == pytest.approx(east, abs=1e-9)
    assert math.cos(b) == pytest.approx(north, abs=1e-9)


@given(st.floats(-3600.0, 3600.0))
def test_heading_bearing_heading_round_trip(heading: float) -> None:
    bearing = bearing_from_heading_deg(heading)
    assert 0.0 <= bearing < 360.0
    back = heading_from_bearing_deg(bearing)
    assert -180.0 < back <= 180.0
    turns = (back - heading) / 360.0
    assert turns == pytest.approx(round(turns), abs=1e-12)  # the same heading up to whole turns


@given(st.floats(0.0, 360.0, exclude_max=True))
def test_bearing_heading_bearing_round_trip(bearing: float) -> None:
    again = bearing_from_heading_deg(heading_from_bearing_deg(bearing))
    assert min(abs(again - bearing), 360.0 - abs(again - bearing)) <= 1e-9
