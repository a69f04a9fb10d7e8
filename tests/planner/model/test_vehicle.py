"""Kinematics against independent oracles: numerical integration of the ODE and hand values."""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from planner.model.errors import InvalidParameter
from planner.model.vehicle import (
    CORNERS,
    RAD_S_TO_RPM,
    VEHICLE_RANGES,
    Slip,
    Vehicle,
    arc_step,
    body_points,
    forward_kinematics,
    inverse_kinematics,
    max_wheel_speed_rad_per_step,
    rollout,
    sinc,
    subposes,
    wheel_speeds,
)
from tests.common import NO_SLIP, VEHICLE

wheel_rad = st.floats(-20.0, 20.0)
slip_ratio = st.floats(0.0, 0.9)
step_m = st.floats(-3.0, 3.0)
turn_rad = st.floats(-1.0, 1.0)


def not_tiny(x: float) -> bool:
    """scipy's DOP853 step control breaks on right-hand sides of 1e-158 (and 0/0 on zero)."""
    return x == 0.0 or abs(x) >= 1e-6


ode_step_m = step_m.filter(not_tiny)
ode_turn_rad = turn_rad.filter(not_tiny)
coordinate_m = st.floats(-100.0, 100.0)
heading_rad = st.floats(-math.pi, math.pi)


def integrate_arc(pose: np.ndarray, v: float, omega: float) -> Any:
    """Dense solution over one step of x' = v cos th, y' = v sin th, th' = omega, t in [0, 1]."""

    def rhs(_t: float, q: np.ndarray) -> list[float]:
        return [v * math.cos(q[2]), v * math.sin(q[2]), omega]

    return solve_ivp(
        rhs, (0.0, 1.0), pose, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True
    )


def ode_step(pose: np.ndarray, v: float, omega: float) -> np.ndarray:
    sol = integrate_arc(pose, v, omega)
    assert sol.success
    return np.asarray(sol.y[:, -1])


# --- wheel speeds <-> body velocity -----------------------------------------------------------


@given(wl=wheel_rad, wr=wheel_rad, il=slip_ratio, ir=slip_ratio)
def test_inverse_of_forward_kinematics_is_identity(
    wl: float, wr: float, il: float, ir: float
) -> None:
    slip = Slip(il, ir)
    v, omega = forward_kinematics(wl, wr, VEHICLE, slip)
    left, right = inverse_kinematics(v, omega, VEHICLE, slip)
    # 1/(1 - i) <= 10 amplifies rounding of |w| <= 20 rad to ~1e-13
    assert float(left) == pytest.approx(wl, abs=1e-9)
    assert float(right) == pytest.approx(wr, abs=1e-9)


@given(v=step_m, omega=turn_rad, il=slip_ratio, ir=slip_ratio)
def test_forward_of_inverse_kinematics_is_identity(
    v: float, omega: float, il: float, ir: float
) -> None:
    slip = Slip(il, ir)
    left, right = inverse_kinematics(v, omega, VEHICLE, slip)
    v2, omega2 = forward_kinematics(left, right, VEHICLE, slip)
    assert float(v2) == pytest.approx(v, abs=1e-9)
    assert float(omega2) == pytest.approx(omega, abs=1e-9)


def test_forward_kinematics_hand_values() -> None:
    # r = 0.3 m, B = 2.2 m. Counter-rotating tracks spin in place, left turn positive.
    v, omega = forward_kinematics(-1.0, 1.0, VEHICLE, NO_SLIP)
    assert float(v) == pytest.approx(0.0, abs=1e-15)
    assert float(omega) == pytest.approx(2 * 0.3 / 2.2, rel=1e-12)
    # Right track slipping half: traction speeds -0.3 and 0.15 m/s.
    v, omega = forward_kinematics(-1.0, 1.0, VEHICLE, Slip(0.0, 0.5))
    assert float(v) == pytest.approx((-0.3 + 0.15) / 2, rel=1e-12)
    assert float(omega) == pytest.approx((0.15 + 0.3) / 2.2, rel=1e-12)


def test_kinematics_broadcast_over_arrays() -> None:
    wl = np.array([0.0, 1.0, -2.0])
    wr = np.array([1.0, 1.0, 3.0])
    v, omega = forward_kinematics(wl, wr, VEHICLE, NO_SLIP)
    assert v.shape == omega.shape == (3,)
    left, right = inverse_kinematics(v, omega, VEHICLE, NO_SLIP)
    np.testing.assert_allclose(left, wl, atol=1e-12)
    np.testing.assert_allclose(right, wr, atol=1e-12)


def test_wheel_speeds_units_rad_s_and_rpm() -> None:
    # 0.8 m in 300 s on r = 0.3 m wheels without slip: 0.8 / 300 / 0.3 rad/s on both tracks.
    w = wheel_speeds(0.8, 0.0, VEHICLE, NO_SLIP, 300.0)
    assert w.left_rad_s == pytest.approx(0.8 / 90.0, rel=1e-12)
    assert w.right_rad_s == pytest.approx(0.8 / 90.0, rel=1e-12)
    assert w.left_rpm == pytest.approx(0.8 / 90.0 * 60.0 / (2.0 * math.pi), rel=1e-12)
    assert w.left_rpm == pytest.approx(0.0848826363, rel=1e-9)
    assert math.isclose(RAD_S_TO_RPM, 9.549296585513721, rel_tol=1e-15)  # 1 rad/s in rpm
    # Turning 3 deg in place at 0.225 slip: +-omega*B / (2 r (1 - i)) / dt.
    turn = math.radians(3.0)
    w = wheel_speeds(0.0, turn, VEHICLE, Slip(), 300.0)
    expected = turn * 2.2 / (2 * 0.3 * 0.775) / 300.0
    assert w.right_rad_s == pytest.approx(expected, rel=1e-12)
    assert w.left_rad_s == pytest.approx(-expected, rel=1e-12)


def test_wheel_speed_limit_in_rad_per_step() -> None:
    # 0.15 rpm = 0.15 * 2 pi / 60 rad/s; over 300 s that is 1.5 pi rad.
    assert max_wheel_speed_rad_per_step(VEHICLE, 300.0) == pytest.approx(1.5 * math.pi, rel=1e-12)


def test_default_drive_admits_the_default_step_limits() -> None:
    # Vehicle's docstring: 0.8 m/step with 3 deg/step at 0.225 slip needs about 0.12 rpm.
    w = wheel_speeds(0.8, math.radians(3.0), VEHICLE, Slip(), 300.0)
    assert 0.11 < w.right_rpm < 0.125
    assert max(abs(w.left_rpm), abs(w.right_rpm)) < VEHICLE.max_wheel_speed_rpm


def test_vehicle_rejects_a_gauge_wider_than_the_body() -> None:
    with pytest.raises(InvalidParameter, match="track_gauge_m"):
        Vehicle(width_m=2.0, track_gauge_m=2.2)


SUBNORMAL = 2.2e-313
"""Positive, finite, and below the smallest normal double (2.2e-308): its reciprocal overflows."""


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("track_gauge_m", SUBNORMAL),  # the value that gave a 500 (issue 8)
        ("track_gauge_m", 0.01),  # 1 cm between the tracks: no machine
        ("wheel_radius_m", SUBNORMAL),
        ("wheel_radius_m", 1e-3),
        ("length_m", SUBNORMAL),
        ("length_m", 1e4),  # a 10 km machine
        ("width_m", SUBNORMAL),
        ("width_m", 100.0),
        ("max_wheel_speed_rpm", SUBNORMAL),
        ("max_wheel_speed_rpm", 1e6),
        ("reference_from_front_m", -SUBNORMAL),
        ("reference_from_front_m", 11.0),  # behind the 10 m body's rear
    ],
)
def test_vehicle_outside_its_physical_range_is_refused_naming_the_field(
    name: str, value: float
) -> None:
    assert 0.0 < SUBNORMAL < sys.float_info.min
    with pytest.raises(InvalidParameter) as info:
        Vehicle(**{name: value})
    assert info.value.field == f"vehicle.{name}"
    assert repr(value) in info.value.message


def test_vehicle_ranges_hold_the_defaults_and_admit_their_bounds() -> None:
    default = Vehicle()
    for name, (lo, hi) in VEHICLE_RANGES.items():
        assert lo <= getattr(default, name) <= hi, name
    # a small machine at every lower bound and a large one at every upper bound are valid
    # (P at the front of the small one; the gauge at most the width, as on every machine)
    Vehicle(
        length_m=1.0,
        width_m=0.5,
        reference_from_front_m=0.0,
        track_gauge_m=0.1,
        wheel_radius_m=0.01,
        max_wheel_speed_rpm=1e-4,
    )
    Vehicle(
        length_m=100.0,
        width_m=20.0,
        reference_from_front_m=100.0,
        track_gauge_m=20.0,
        wheel_radius_m=5.0,
        max_wheel_speed_rpm=1e3,
    )
    assert set(VEHICLE_RANGES) == set(Vehicle.__dataclass_fields__)  # every field has one


# --- the exact arc ------------------------------------------------------------------------------


@settings(deadline=None)
@given(x=coordinate_m, y=coordinate_m, th=heading_rad, v=ode_step_m, omega=ode_turn_rad)
def test_arc_step_matches_integrated_ode(
    x: float, y: float, th: float, v: float, omega: float
) -> None:
    assume(v != 0.0 or omega != 0.0)  # standing still: nothing to integrate
    pose = np.array([x, y, th])
    np.testing.assert_allclose(
        arc_step(pose, v, omega), ode_step(pose, v, omega), rtol=0, atol=1e-9
    )


@pytest.mark.parametrize("th", [0.0, 1.0, math.radians(95.0), -2.5])
def test_arc_step_without_turn_is_a_straight_translation(th: float) -> None:
    pose = np.array([0.8, -3.0, th])
    expected = [0.8 + 0.7 * math.cos(th), -3.0 + 0.7 * math.sin(th), th]
    np.testing.assert_allclose(arc_step(pose, 0.7, 0.0), expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("omega", [1e-9, -1e-9, 1e-4, -1e-4])
def test_arc_step_at_tiny_turns_is_continuous_and_matches_the_ode(omega: float) -> None:
    pose = np.array([0.8, 0.0, math.radians(95.0)])
    v = 0.8
    turned = arc_step(pose, v, omega)
    straight = arc_step(pose, v, 0.0)
    # The arc leaves the chord by v*omega/2 sideways and turns by omega: O(omega) apart.
    # (1e-15: rounding of th + omega at th ~ 1.7 rad)
    assert np.max(np.abs(turned - straight)) <= abs(omega) + 1e-15
    assert turned[2] - straight[2] == pytest.approx(omega, abs=1e-15)
    np.testing.assert_allclose(turned, ode_step(pose, v, omega), rtol=0, atol=1e-9)


def test_arc_step_at_a_small_turn_matches_the_closed_form() -> None:
    # x' = x + (v/omega)(sin(th + omega) - sin th): well conditioned at omega = 1e-4.
    x, y, th, v, omega = 0.8, 0.0, math.radians(95.0), 0.8, 1e-4
    radius = v / omega
    expected = [
        x + radius * (math.sin(th + omega) - math.sin(th)),
        y - radius * (math.cos(th + omega) - math.cos(th)),
        th + omega,
    ]
    np.testing.assert_allclose(arc_step([x, y, th], v, omega), expected, rtol=0, atol=1e-10)


def test_sinc_against_its_definition_and_series() -> None:
    u = np.array([1e-3, 0.01, 0.5, 1.0, 3.0])
    np.testing.assert_allclose(sinc(u), np.sin(u) / u, rtol=1e-14)
    tiny = np.array([0.0, 1e-9, 1e-6, 5e-4])
    np.testing.assert_allclose(sinc(tiny), 1 - tiny**2 / 6 + tiny**4 / 120, rtol=1e-15)


# --- rollout and sub-poses ----------------------------------------------------------------------

controls = st.integers(1, 6).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(1e-6, 1.0), min_size=n, max_size=n),
        st.lists(st.floats(-0.3, 0.3).filter(not_tiny), min_size=n, max_size=n),
    )
)


@settings(deadline=None, max_examples=40)
@given(ctrl=controls, per_step=st.integers(1, 7))
def test_subposes_hit_the_rollout_at_step_ends_and_follow_the_ode_between(
    ctrl: tuple[list[float], list[float]], per_step: int
) -> None:
    v, omega = (np.array(c) for c in ctrl)
    start = np.array([0.8, 0.0, math.radians(95.0)])
    poses = rollout(start, v, omega)
    sub = subposes(start, v, omega, per_step)
    assert sub.shape == (v.size * per_step + 1, 3)
    np.testing.assert_allclose(sub[::per_step], poses, rtol=0, atol=1e-12)
    for k in range(v.size):
        sol = integrate_arc(poses[k], float(v[k]), float(omega[k]))
        times = np.arange(1, per_step + 1) / per_step
        expected = sol.sol(times).T
        np.testing.assert_allclose(
            sub[k * per_step + 1 : (k + 1) * per_step + 1], expected, rtol=0, atol=1e-9
        )


def test_rollout_chains_arc_steps() -> None:
    v = np.array([0.8, 0.5, 0.0])
    omega = np.array([0.05, -0.02, 0.3])
    poses = rollout([1.0, 2.0, 0.3], v, omega)
    assert poses.shape == (4, 3)
    pose = np.array([1.0, 2.0, 0.3])
    for k in range(3):
        pose = ode_step(pose, float(v[k]), float(omega[k]))
        np.testing.assert_allclose(poses[k + 1], pose, rtol=0, atol=1e-9)


def test_subposes_without_steps_is_the_start() -> None:
    np.testing.assert_array_equal(subposes([1.0, 2.0, 0.3], [], [], 4), [[1.0, 2.0, 0.3]])


def test_subposes_rejects_zero_samples() -> None:
    with pytest.raises(InvalidParameter, match="per_step"):
        subposes([0.0, 0.0, 0.0], [1.0], [0.0], 0)


# --- body points --------------------------------------------------------------------------------


def test_body_points_hand_values_heading_north() -> None:
    pts = body_points([0.0, 0.0, math.pi / 2], Vehicle(reference_from_front_m=3.0))
    # u = (0, 1), n = (-1, 0); a = 3 m, L - a = 7 m, W/2 = 1.4 m.
    expected = {
        "reference": (0.0, 0.0),
        "head": (0.0, 3.0),
        "rear": (0.0, -7.0),
        "front_left": (-1.4, 3.0),
        "rear_left": (-1.4, -7.0),
        "rear_right": (1.4, -7.0),
        "front_right": (1.4, 3.0),
    }
    for name, xy in expected.items():
        np.testing.assert_allclose(pts[name], xy, rtol=0, atol=1e-12, err_msg=name)


def test_corners_form_a_counter_clockwise_ring() -> None:
    pts = body_points([0.3, -0.2, 2.0], VEHICLE)
    ring = shapely.LinearRing([pts[name] for name in CORNERS])
    assert ring.is_ccw
