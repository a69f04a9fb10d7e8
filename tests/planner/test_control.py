"""The sliding-mode tracking law: pose error, closed-loop convergence, clamping to the limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.control import (
    CommandLimits,
    ControllerGains,
    clamp,
    pose_error,
    sliding_mode,
    track,
)
from planner.errors import InvalidParameter
from planner.vehicle import Slip, arc_step, max_wheel_speed_rad_per_step
from tests.common import VEHICLE

LIMITS = CommandLimits(
    max_step_m=0.8,
    max_turn_rad_per_step=math.radians(3.0),
    max_wheel_rad_per_step=max_wheel_speed_rad_per_step(VEHICLE, 300.0),
)
SLIP = Slip(0.2, 0.3)


def ik_oracle(v: float, omega: float, slip: Slip) -> tuple[float, float]:
    """docs/model.md: wL = (2v - omega B) / (2r(1 - iL)), wR = (2v + omega B) / (2r(1 - iR))."""
    r, B = VEHICLE.wheel_radius_m, VEHICLE.track_gauge_m
    return (2 * v - omega * B) / (2 * r * (1 - slip.left)), (2 * v + omega * B) / (
        2 * r * (1 - slip.right)
    )


# --- pose_error ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "reference", "expected"),
    [
        # reference 3 m straight ahead of a vehicle heading +X
        ((1.0, 2.0, 0.0), (4.0, 2.0, 0.0), (3.0, 0.0, 0.0)),
        # vehicle heading +Y: a reference at -X lies to its left
        ((0.0, 0.0, math.pi / 2), (-1.0, 0.0, math.pi / 2), (0.0, 1.0, 0.0)),
        # ... and one at +X to its right, the reference rotated 0.3 rad further left
        ((0.0, 0.0, math.pi / 2), (2.0, 0.0, math.pi / 2 + 0.3), (0.0, -2.0, 0.3)),
        # vehicle heading 45 deg, reference on the diagonal ahead and turned right
        ((1.0, 1.0, math.pi / 4), (2.0, 2.0, 0.0), (math.sqrt(2.0), 0.0, -math.pi / 4)),
        # vehicle heading -X: -X is ahead and -Y is to its left
        ((0.0, 0.0, math.pi), (-1.0, -1.0, math.pi), (1.0, 1.0, 0.0)),
    ],
)
def test_pose_error_hand_cases(pose, reference, expected):
    np.testing.assert_allclose(pose_error(pose, reference), expected, atol=1e-12)


@pytest.mark.parametrize(
    ("theta", "theta_r", "expected"),
    [
        (math.pi - 0.1, -math.pi + 0.1, 0.2),  # across +pi: the short way, not -2pi + 0.2
        (-math.pi + 0.1, math.pi - 0.1, -0.2),
        (3 * math.pi - 0.05, 0.05, 0.1 - math.pi),  # unwrapped input headings
        (0.0, 4 * math.pi + 0.25, 0.25),
    ],
)
def test_pose_error_heading_wraps_across_pi(theta, theta_r, expected):
    te = pose_error((0.0, 0.0, theta), (0.0, 0.0, theta_r))[2]
    assert te == pytest.approx(expected, abs=1e-12)
    assert -math.pi < te <= math.pi


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.floats(-10, 10),
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.floats(-10, 10),
)
def test_pose_error_is_the_reference_in_the_vehicle_frame(x, y, th, xr, yr, thr):
    # oracle: rotate the offset by -theta as a complex number
    rel = complex(xr - x, yr - y) * complex(math.cos(-th), math.sin(-th))
    e = pose_error((x, y, th), (xr, yr, thr))
    np.testing.assert_allclose(e[:2], [rel.real, rel.imag], atol=1e-9)
    assert math.cos(e[2]) == pytest.approx(math.cos(thr - th), abs=1e-9)
    assert math.sin(e[2]) == pytest.approx(math.sin(thr - th), abs=1e-9)


# --- the law on the noise-free error model -------------------------------------------------------


def closed_loop_errors(
    e0: tuple[float, float, float], v_r: float, omega_r: float, gains: ControllerGains, steps: int
) -> np.ndarray:
    """Pose errors (steps, 3) of the unclamped law with exact arc steps: the reference drives
    its own (v_r, omega_r), the vehicle the commanded (v, omega), both held over the step."""
    ref = np.array([3.0, -1.0, 0.4])
    th = ref[2] - e0[2]
    c, s = math.cos(th), math.sin(th)
    pose = np.array([ref[0] - (c * e0[0] - s * e0[1]), ref[1] - (s * e0[0] + c * e0[1]), th])
    out = np.empty((steps, 3))
    for k in range(steps):
        out[k] = pose_error(pose, ref)
        v, omega = sliding_mode(out[k], v_r, omega_r, 0.0, gains)
        pose = arc_step(pose, v, omega)
        ref = arc_step(ref, v_r, omega_r)
    return out


def test_closed_loop_starts_from_the_requested_error():
    e = closed_loop_errors((0.1, -0.2, 0.05), 0.6, 0.01, ControllerGains(), 1)
    np.testing.assert_allclose(e[0], [0.1, -0.2, 0.05], atol=1e-12)


# Small gains (k = 0.3, small reaching terms, an effective linear gain of at most 0.4 per step)
# and V = s1^2 + s2^2 + ye^2 / 2. The sliding variables alone are not enough: s = 0 on the whole
# manifold te = -arctan(vr ye), where ye is still decaying, and the held-control step excites s
# again at second order. On that manifold ye' = -vr sin(arctan(vr ye)), so a ye^2 term takes
# over; its weight must stay below ~1, else the transient growth of ye while te points away
# dominates. Over |xe|, |ye| <= 0.3 m, |te| <= 0.1 rad, 0.5 <= vr <= 0.8 m/step and
# |omega_r| <= 0.05 rad/step this V contracts by at least ~0.8 per step (scanned offline), so
# "decreases by 5 % every step" leaves a margin.
SMALL_GAINS = ControllerGains(k1=0.3, k2=0.3, eps1=0.005, eps2=0.001)


def lyapunov(errors: np.ndarray, v_r: float, gains: ControllerGains) -> np.ndarray:
    xe, ye, te = errors.T
    s1, s2 = xe, te + np.arctan(gains.k_lateral * v_r * ye)
    return s1**2 + s2**2 + 0.5 * ye**2


small_errors = st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.1, 0.1))


@settings(max_examples=60, deadline=None)
@given(small_errors, st.floats(0.5, 0.8), st.floats(-0.05, 0.05))
def test_small_gain_law_decreases_the_lyapunov_function_every_step(e0, v_r, omega_r):
    errors = closed_loop_errors(e0, v_r, omega_r, SMALL_GAINS, 100)
    V = lyapunov(errors, v_r, SMALL_GAINS)
    live = V[:-1] > 1e-18  # below that, round-off of the poses (tens of metres) dominates
    assert np.all(V[1:][live] <= 0.95 * V[:-1][live])
    assert np.all(np.abs(errors[-1]) < 1e-6)


@settings(max_examples=40, deadline=None)
@given(small_errors, st.floats(0.5, 0.8), st.floats(-0.05, 0.05))
def test_default_gains_drive_every_error_component_to_zero(e0, v_r, omega_r):
    errors = closed_loop_errors(e0, v_r, omega_r, ControllerGains(), 80)
    assert np.all(np.abs(errors[-1]) < 1e-6)
    # and the error does not blow up on the way
    assert np.all(np.abs(errors[:, :2]) < 0.6)


@st.composite
def accepted_gains(draw) -> ControllerGains:
    """Gains the validation accepts: k + eps/delta < 1 on each channel."""
    k1, k2 = draw(st.floats(0.0, 0.95)), draw(st.floats(0.0, 0.95))
    d1, d2 = draw(st.floats(1e-3, 1.0)), draw(st.floats(1e-3, 0.1))
    share1, share2 = draw(st.floats(0.0, 0.99)), draw(st.floats(0.0, 0.99))
    return ControllerGains(
        k1=k1,
        k2=k2,
        eps1=share1 * (1.0 - k1) * d1,
        eps2=share2 * (1.0 - k2) * d2,
        delta1=d1,
        delta2=d2,
        k_lateral=draw(st.floats(0.0, 10.0)),
    )


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 0.8), st.floats(-0.05, 0.05), st.floats(-0.5, 0.5), accepted_gains())
def test_zero_error_gives_the_reference_controls_exactly(v_r, omega_r, vr_dot, gains):
    v, omega = sliding_mode([0.0, 0.0, 0.0], v_r, omega_r, vr_dot, gains)
    assert v == v_r
    assert omega == omega_r


def test_law_signs_turn_towards_the_reference():
    g = ControllerGains()
    v_ahead, _ = sliding_mode([0.1, 0.0, 0.0], 0.5, 0.0, 0.0, g)
    v_behind, _ = sliding_mode([-0.1, 0.0, 0.0], 0.5, 0.0, 0.0, g)
    assert v_ahead > 0.5 > v_behind  # catch up with a reference ahead, wait for one behind
    _, w_left = sliding_mode([0.0, 0.1, 0.0], 0.5, 0.0, 0.0, g)
    _, w_rot = sliding_mode([0.0, 0.0, 0.02], 0.5, 0.0, 0.0, g)
    assert w_left > 0.0  # reference to the left: turn left
    assert w_rot > 0.0  # reference heading further left: turn left


@pytest.mark.parametrize(
    "kwargs",
    [
        {"k1": 1.0},
        {"k2": 1.0},
        {"k1": 0.9, "eps1": 0.01, "delta1": 0.05},  # 0.9 + 0.2: one step overshoots
        {"k2": 0.9, "eps2": 0.002, "delta2": 0.01},
    ],
)
def test_gains_of_one_step_or_more_are_rejected(kwargs):
    with pytest.raises(InvalidParameter):
        ControllerGains(**kwargs)


# --- clamp ---------------------------------------------------------------------------------------


def test_command_within_limits_is_unchanged_and_not_saturated():
    cmd = clamp(0.5, 0.02, LIMITS, VEHICLE, SLIP)
    assert (cmd.v_m_per_step, cmd.omega_rad_per_step) == (0.5, 0.02)
    assert not cmd.saturated


def test_wheel_speeds_follow_the_inverse_kinematics_with_the_given_slip():
    cmd = clamp(0.5, 0.02, LIMITS, VEHICLE, SLIP)
    wl, wr = ik_oracle(0.5, 0.02, SLIP)
    assert cmd.wheel_left_rad_per_step == pytest.approx(wl, rel=1e-12)
    assert cmd.wheel_right_rad_per_step == pytest.approx(wr, rel=1e-12)
    nominal = clamp(0.5, 0.02, LIMITS, VEHICLE, Slip())
    assert nominal.wheel_left_rad_per_step != pytest.approx(wl)  # the slip is really used


def test_reverse_is_clamped_to_standstill():
    cmd = clamp(-0.3, 0.01, LIMITS, VEHICLE, SLIP)
    assert cmd.v_m_per_step == 0.0
    assert cmd.omega_rad_per_step == 0.01
    assert cmd.saturated
    wl, wr = ik_oracle(0.0, 0.01, SLIP)
    assert (cmd.wheel_left_rad_per_step, cmd.wheel_right_rad_per_step) == pytest.approx((wl, wr))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_turn_and_step_are_clamped_to_their_limits(sign):
    cmd = clamp(0.5, sign * 0.2, LIMITS, VEHICLE, SLIP)
    assert cmd.omega_rad_per_step == sign * LIMITS.max_turn_rad_per_step
    assert cmd.v_m_per_step == 0.5
    assert cmd.saturated
    long = clamp(1.5, 0.0, LIMITS, VEHICLE, SLIP)
    assert long.v_m_per_step == LIMITS.max_step_m
    assert long.saturated


def test_wheel_limit_scales_step_and_turn_together():
    tight = CommandLimits(0.8, math.radians(3.0), max_wheel_rad_per_step=2.0)
    v, omega = 0.7, 0.04  # within the step and turn limits; the right wheel needs ~3.5 rad/step
    wl0, wr0 = ik_oracle(v, omega, SLIP)
    assert max(abs(wl0), abs(wr0)) > 2.0
    cmd = clamp(v, omega, tight, VEHICLE, SLIP)
    assert cmd.saturated
    assert cmd.omega_rad_per_step / cmd.v_m_per_step == pytest.approx(omega / v, rel=1e-12)
    scale = 2.0 / max(abs(wl0), abs(wr0))
    assert cmd.v_m_per_step == pytest.approx(v * scale, rel=1e-12)
    peak = max(abs(cmd.wheel_left_rad_per_step), abs(cmd.wheel_right_rad_per_step))
    assert peak == pytest.approx(2.0, rel=1e-12)
    wl, wr = ik_oracle(cmd.v_m_per_step, cmd.omega_rad_per_step, SLIP)
    assert cmd.wheel_left_rad_per_step == pytest.approx(wl, rel=1e-12)
    assert cmd.wheel_right_rad_per_step == pytest.approx(wr, rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-2.0, 2.0),
    st.floats(-0.3, 0.3),
    st.floats(0.0, 0.6),
    st.floats(0.0, 0.6),
    st.floats(0.5, 6.0),
)
def test_clamped_command_satisfies_every_limit(v, omega, slip_l, slip_r, wheel_max):
    slip = Slip(slip_l, slip_r)
    limits = CommandLimits(0.8, math.radians(3.0), wheel_max)
    cmd = clamp(v, omega, limits, VEHICLE, slip)
    assert 0.0 <= cmd.v_m_per_step <= limits.max_step_m
    assert abs(cmd.omega_rad_per_step) <= limits.max_turn_rad_per_step
    peak = max(abs(cmd.wheel_left_rad_per_step), abs(cmd.wheel_right_rad_per_step))
    assert peak <= wheel_max * (1 + 1e-12)
    wl, wr = ik_oracle(cmd.v_m_per_step, cmd.omega_rad_per_step, slip)
    assert cmd.wheel_left_rad_per_step == pytest.approx(wl, rel=1e-9, abs=1e-12)
    assert cmd.wheel_right_rad_per_step == pytest.approx(wr, rel=1e-9, abs=1e-12)
    unchanged = math.isclose(cmd.v_m_per_step, v, abs_tol=1e-12) and math.isclose(
        cmd.omega_rad_per_step, omega, abs_tol=1e-12
    )
    assert cmd.saturated == (not unchanged)
    inside = (
        0.0 <= v <= limits.max_step_m
        and abs(omega) <= limits.max_turn_rad_per_step
        and max(abs(w) for w in ik_oracle(v, omega, slip)) <= wheel_max
    )
    if inside:
        assert not cmd.saturated
        assert (cmd.v_m_per_step, cmd.omega_rad_per_step) == (v, omega)


def test_track_is_the_law_then_the_clamp():
    pose, ref = (0.1, -0.05, 1.5), (0.0, 0.3, 1.55)
    cmd = track(pose, ref, 0.6, 0.01, 0.0, ControllerGains(), LIMITS, VEHICLE, SLIP)
    v, omega = sliding_mode(pose_error(pose, ref), 0.6, 0.01, 0.0, ControllerGains())
    assert cmd == clamp(v, omega, LIMITS, VEHICLE, SLIP)
