"""The NLP's centre-line pieces against the roadway's own closest-point frame.

``bend_frame.ca_road_frame`` (a division-free arc offset in CasADi, chosen per piece by the
start normals) and ``CentreLine.to_road`` (a closest-point search over every element) are two
independent ways to the same (s, d); the circle case is also checked by hand.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.model.centre_line import ArcElement, CentreLine, LineElement
from planner.model.errors import InvalidGeometry
from planner.model.roadway import Roadway
from planner.planning.bend_frame import PIECES, ca_road_frame, pieces_in_window

_x, _y = ca.SX.sym("x"), ca.SX.sym("y")
_p = ca.SX.sym("p", PIECES * 5)
FRAME = ca.Function("frame", [_x, _y, _p], list(ca_road_frame(_x, _y, _p)))

BEND = Roadway.from_centre_line(
    CentreLine(2.0, 0.0, math.pi / 2, (LineElement(8.0), ArcElement(20.0, 30.0, "right"))), 5.0
)
S_BEND = Roadway.from_centre_line(
    CentreLine(
        0.0,
        0.0,
        0.3,
        (ArcElement(6.0, 20.0, "left"), LineElement(4.0), ArcElement(12.0, 25.0, "right")),
    ),
    5.0,
)


def nlp_frame_of(road: Roadway, s0: float, points: np.ndarray, mirror: bool) -> np.ndarray:
    """Mine points to the NLP frame: the tangent frame at chainage s0, mirrored if asked."""
    ox, oy, oh = road.pose_to_mine(np.array([s0, 0.0, 0.0]))
    rel = points - np.array([ox, oy])
    x = rel[:, 0] * math.cos(oh) + rel[:, 1] * math.sin(oh)
    y = -rel[:, 0] * math.sin(oh) + rel[:, 1] * math.cos(oh)
    return np.stack([x, -y if mirror else y], axis=-1)


def evaluate(pieces: np.ndarray, xy: np.ndarray) -> np.ndarray:
    out = [np.array(FRAME(x, y, pieces.ravel())).ravel() for x, y in xy]
    return np.array(out)


@pytest.mark.parametrize("road", [Roadway(), BEND, S_BEND], ids=["straight", "bend", "s-bend"])
@pytest.mark.parametrize("mirror", [False, True])
@pytest.mark.parametrize("s0", [-3.0, 2.0, 9.5])
def test_pieces_give_the_roadway_frame(road: Roadway, mirror: bool, s0: float) -> None:
    rng = np.random.default_rng(7)
    s = rng.uniform(s0 - 8.0, s0 + 16.0, 300)
    d = rng.uniform(-6.0, 6.0, 300)
    points = road.to_mine(np.stack([s, d], axis=-1))
    pieces = pieces_in_window(road, s0, 8.0, 16.0, mirror)
    got = evaluate(pieces, nlp_frame_of(road, s0, points, mirror))
    sign = -1.0 if mirror else 1.0
    np.testing.assert_allclose(got[:, 0] + s0, s, atol=1e-9)
    np.testing.assert_allclose(sign * got[:, 1], d, atol=1e-9)
    tangent = road.tangent_heading_at(s) - road.tangent_heading_at(s0)
    dh = np.mod(sign * got[:, 2] - tangent + math.pi, 2 * math.pi) - math.pi
    np.testing.assert_allclose(dh, 0.0, atol=1e-9)


def test_a_circle_by_hand() -> None:
    # a left arc of radius 30 m from the origin heading +x: centre (0, 30); a point at radius
    # 30 - 2 and angle phi from the start has s = 30 phi and d = +2 (towards the centre)
    road = Roadway.from_centre_line(CentreLine(0.0, 0.0, 0.0, (ArcElement(40.0, 30.0, "left"),)))
    pieces = pieces_in_window(road, 0.0, 1.0, 35.0, False)
    for phi in (0.1, 0.5, 1.0):
        x, y = 28.0 * math.sin(phi), 30.0 - 28.0 * math.cos(phi)
        sigma, d, heading = evaluate(pieces, np.array([[x, y]]))[0]
        assert sigma == pytest.approx(30.0 * phi, abs=1e-9)
        assert d == pytest.approx(2.0, abs=1e-9)
        assert heading == pytest.approx(phi, abs=1e-12)


def test_too_many_elements_in_reach_are_refused() -> None:
    short = tuple(LineElement(1.0) if i % 2 else ArcElement(1.0, 40.0, "left") for i in range(8))
    road = Roadway.from_centre_line(CentreLine(0.0, 0.0, 0.0, short))
    with pytest.raises(InvalidGeometry, match=r"roadway\.centre_line\.elements"):
        pieces_in_window(road, 2.0, 5.0, 10.0, False)


@settings(max_examples=60, deadline=None)
@given(
    radius=st.floats(16.0, 200.0),
    right=st.booleans(),
    s=st.floats(-5.0, 40.0),
    d=st.floats(-4.0, 4.0),
)
def test_any_bend_any_point_within_reach(radius: float, right: bool, s: float, d: float) -> None:
    elements = (LineElement(5.0), ArcElement(20.0, radius, "right" if right else "left"))
    road = Roadway.from_centre_line(CentreLine(1.0, -2.0, 1.1, elements))
    point = road.to_mine(np.array([[s, d]]))
    pieces = pieces_in_window(road, 3.0, 10.0, 40.0, False)
    sigma, dd, _ = evaluate(pieces, nlp_frame_of(road, 3.0, point, False))[0]
    assert sigma + 3.0 == pytest.approx(s, abs=1e-8)
    assert dd == pytest.approx(d, abs=1e-8)
