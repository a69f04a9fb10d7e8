"""The sliding-mode tracking law: pose error, closed-loop convergence, clamping to the limits."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.control.law import (
    CommandLimits,
    ControllerGains,
    clamp,
    pose_in_frame,
    sliding_mode,
    track,
)
from planner.model.errors import InvalidParameter
from planner.model.vehicle import Slip, arc_step, max_wheel_speed_rad_per_step
from planner.sim.scenarios import CLEAN_GAINS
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


# --- pose_in_frame: the law's error, the reference seen from the vehicle -------------------------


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
def test_the_error_hand_cases(pose, reference, expected):
    np.testing.assert_allclose(pose_in_frame(reference, pose), expected, atol=1e-12)


@pytest.mark.parametrize(
    ("theta", "theta_r", "expected"),
    [
        (math.pi - 0.1, -math.pi + 0.1, 0.2),  # across +pi: the short way, not -2pi + 0.2
        (-math.pi + 0.1, math.pi - 0.1, -0.2),
        (3 * math.pi - 0.05, 0.05, 0.1 - math.pi),  # unwrapped input headings
        (0.0, 4 * math.pi + 0.25, 0.25),
    ],
)
def test_the_error_heading_wraps_across_pi(theta, theta_r, expected):
    te = pose_in_frame((0.0, 0.0, theta_r), (0.0, 0.0, theta))[2]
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
def test_the_error_is_the_reference_in_the_vehicle_frame(x, y, th, xr, yr, thr):
    # oracle: rotate the offset by -theta as a complex number
    rel = complex(xr - x, yr - y) * complex(math.cos(-th), math.sin(-th))
    e = pose_in_frame((xr, yr, thr), (x, y, th))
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
        out[k] = pose_in_frame(ref, pose)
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
def accepted_gains(draw, k_lateral_max: float = 10.0) -> ControllerGains:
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
        k_lateral=draw(st.floats(0.0, k_lateral_max)),
        turn_authority_floor=draw(st.floats(0.05, 1.0)),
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
        {"turn_authority_floor": 0.0},  # the division could reach zero again
        {"turn_authority_floor": 1.5},  # would change the law where it is well-conditioned
    ],
)
def test_gains_of_one_step_or_more_are_rejected(kwargs):
    with pytest.raises(InvalidParameter):
        ControllerGains(**kwargs)


# --- the law against an independent solve of the reaching law ------------------------------------
#
# The oracle differentiates the switching functions symbolically (CasADi), takes their rates along
# the error dynamics of docs/model.md, section "Tracking", and solves the two reaching laws for
# (v, omega) with a linear solve. It shares no code with planner.control.law.


def _switching_rates() -> ca.Function:
    """``(M, f)`` with ``[s1'; s2'] = M [v; omega] + f`` along the error dynamics."""
    xe, ye, te, vr, wr, vr_dot, c, v, w = (
        ca.SX.sym(n) for n in ("xe", "ye", "te", "vr", "wr", "vr_dot", "c", "v", "w")
    )
    state = ca.vertcat(xe, ye, te, vr)
    rates = ca.vertcat(w * ye - v + vr * ca.cos(te), -w * xe + vr * ca.sin(te), wr - w, vr_dot)
    s = ca.vertcat(xe, te + ca.atan(c * vr * ye))
    s_dot = ca.jtimes(s, state, rates)  # chain rule: ds/d(state) times the state's rates
    u = ca.vertcat(v, w)
    M = ca.jacobian(s_dot, u)
    f = ca.substitute(s_dot, u, ca.DM.zeros(2))
    return ca.Function("switching_rates", [xe, ye, te, vr, wr, vr_dot, c], [M, f])


SWITCHING_RATES = _switching_rates()


def reaching(s: float, k: float, eps: float, delta: float) -> float:
    """The exponential reaching law's demanded rate s' = -eps s/(|s| + delta) - k s."""
    return -eps * s / (abs(s) + delta) - k * s


def oracle_law(
    error: tuple[float, float, float],
    v_r: float,
    omega_r: float,
    vr_dot: float,
    g: ControllerGains,
    floored: bool = False,
) -> tuple[float, float, float]:
    """``(v, omega, turn authority)`` solving ``s' = reaching(s)`` for both channels.

    The turn authority is ``-d s2'/d omega``. With ``floored`` it is raised to the floor before
    the solve: the documented safeguard, "divide by at least the floor"."""
    xe, ye, te = error
    M_dm, f_dm = SWITCHING_RATES(xe, ye, te, v_r, omega_r, vr_dot, g.k_lateral)
    M, f = np.array(M_dm), np.array(f_dm).ravel()
    authority = -M[1, 1]
    if floored:
        M[1, 1] = -max(authority, g.turn_authority_floor)
    s1, s2 = xe, te + math.atan(g.k_lateral * v_r * ye)
    target = np.array([reaching(s1, g.k1, g.eps1, g.delta1), reaching(s2, g.k2, g.eps2, g.delta2)])
    v, omega = np.linalg.solve(M, target - f)
    return float(v), float(omega), float(authority)


def test_oracle_matrix_is_the_hand_derivation():
    # a check of the oracle itself: s1' = -v + omega ye + vr cos te, and
    # s2' = (omega_r - omega) + dA/dye (-omega xe + vr sin te) + dA/dvr vr_dot
    xe, ye, te, vr, wr, vr_dot, c = 0.4, -0.7, 0.3, 0.6, 0.02, 0.1, 1.5
    M, f = (np.array(a) for a in SWITCHING_RATES(xe, ye, te, vr, wr, vr_dot, c))
    q = 1.0 + (c * vr * ye) ** 2
    np.testing.assert_allclose(M, [[-1.0, ye], [0.0, -1.0 - c * vr / q * xe]], rtol=1e-14)
    f2 = wr + c * vr / q * vr * math.sin(te) + c * ye / q * vr_dot
    np.testing.assert_allclose(f.ravel(), [vr * math.cos(te), f2], rtol=1e-14)


# Errors inside the corridor: lateral within 2.5 m, along within a few metres, heading up to about
# 94 deg (the 93 deg jump included).
BOX_ERRORS = st.tuples(st.floats(-4.0, 4.0), st.floats(-2.5, 2.5), st.floats(-1.65, 1.65))
REFERENCE_STEP = st.floats(0.0, 0.8)  # [m/step]
REFERENCE_TURN = st.floats(-0.06, 0.06)  # [rad/step]
REFERENCE_STEP_CHANGE = st.floats(-0.8, 0.8)  # [m/step/step]

DEFAULT = ControllerGains()
CLEAN = CLEAN_GAINS  # the noise-free scenarios: k2 = 0.75, eps2 = 0, k_lateral = 1.5


@pytest.mark.parametrize(
    ("error", "v_r", "omega_r", "vr_dot", "gains"),
    [
        ((0.3, -0.4, 0.1), 0.72, 0.0, 0.0, DEFAULT),
        ((-0.5, 1.2, -0.6), 0.72, 0.02, -0.1, DEFAULT),
        ((-0.6, -0.2, 0.05), 0.72, -0.03, 0.0, DEFAULT),  # 0.6 m ahead: authority 0.58
        ((2.0, 2.4, 1.5), 0.5, 0.05, 0.3, DEFAULT),
        ((-0.3, 0.25, -0.04), 0.72, 0.01, 0.0, CLEAN),
        ((0.05, -1.0, 0.3), 0.8, -0.05, -0.8, CLEAN),
    ],
)
def test_law_matches_the_reaching_law_solved_from_the_error_dynamics(
    error, v_r, omega_r, vr_dot, gains
):
    v_o, omega_o, authority = oracle_law(error, v_r, omega_r, vr_dot, gains)
    assert authority >= gains.turn_authority_floor  # the safeguard is not involved here
    v, omega = sliding_mode(error, v_r, omega_r, vr_dot, gains)
    assert omega == pytest.approx(omega_o, rel=1e-10, abs=1e-13)
    assert v == pytest.approx(v_o, rel=1e-10, abs=1e-13)


@settings(max_examples=150, deadline=None)
@given(BOX_ERRORS, REFERENCE_STEP, REFERENCE_TURN, REFERENCE_STEP_CHANGE, accepted_gains(3.0))
def test_law_is_the_papers_wherever_the_turn_authority_is_above_the_floor(
    error, v_r, omega_r, vr_dot, gains
):
    v_o, omega_o, authority = oracle_law(error, v_r, omega_r, vr_dot, gains)
    v, omega = sliding_mode(error, v_r, omega_r, vr_dot, gains)
    if authority >= gains.turn_authority_floor:
        assert omega == pytest.approx(omega_o, rel=1e-9, abs=1e-12)
        assert v == pytest.approx(v_o, rel=1e-9, abs=1e-12)
    else:
        v_f, omega_f, _ = oracle_law(error, v_r, omega_r, vr_dot, gains, floored=True)
        assert omega == pytest.approx(omega_f, rel=1e-9, abs=1e-12)
        assert v == pytest.approx(v_f, rel=1e-9, abs=1e-12)


@st.composite
def safeguarded_cases(draw):
    """Errors whose turn authority (from the oracle) lies below the floor: far enough ahead."""
    gains = draw(accepted_gains(3.0))
    v_r = draw(st.floats(0.2, 0.8))
    ye, te = draw(st.floats(-2.5, 2.5)), draw(st.floats(-1.65, 1.65))
    c = max(gains.k_lateral, 0.25)
    gains = replace(gains, k_lateral=c)
    # authority = 1 + dA/dye xe is affine in xe; take its slope from the oracle at xe = 0 and 1
    a0 = oracle_law((0.0, ye, te), v_r, 0.0, 0.0, gains)[2]
    slope = oracle_law((1.0, ye, te), v_r, 0.0, 0.0, gains)[2] - a0
    target = draw(st.floats(-3.0, gains.turn_authority_floor * 0.999))
    xe = (target - a0) / slope
    return (xe, ye, te), v_r, draw(REFERENCE_TURN), draw(REFERENCE_STEP_CHANGE), gains


@settings(max_examples=100, deadline=None)
@given(safeguarded_cases())
def test_below_the_floor_the_law_divides_by_the_floor(case):
    error, v_r, omega_r, vr_dot, gains = case
    v_f, omega_f, authority = oracle_law(error, v_r, omega_r, vr_dot, gains, floored=True)
    assert authority < gains.turn_authority_floor
    v, omega = sliding_mode(error, v_r, omega_r, vr_dot, gains)
    assert omega == pytest.approx(omega_f, rel=1e-9, abs=1e-12)
    # v still meets the along-track reaching law exactly for the turn commanded
    M, f = (np.array(a) for a in SWITCHING_RATES(*error, v_r, omega_r, vr_dot, gains.k_lateral))
    s1_rate = M[0, 0] * v + M[0, 1] * omega + f.ravel()[0]
    assert s1_rate == pytest.approx(
        reaching(error[0], gains.k1, gains.eps1, gains.delta1), rel=1e-9, abs=1e-12
    )
    assert v == pytest.approx(v_f, rel=1e-9, abs=1e-12)


# --- no singularity: the turn points toward the reference ----------------------------------------


@pytest.mark.parametrize(
    ("gains", "v_r"),
    [(DEFAULT, 0.72), (CLEAN, 0.72), (DEFAULT, 0.5)],
)
@pytest.mark.parametrize("ye", [0.3, -0.3, 0.0])
def test_at_and_beyond_the_old_singularity_the_turn_still_points_toward_the_reference(
    gains, v_r, ye
):
    # The paper's denominator 1 + dA/dye xe vanishes at xe = -(1 + (c vr ye)^2)/(c vr): 1.39 m
    # ahead with the default gains, 0.93 m with the clean ones, exactly 2 m at vr = 0.5.
    c = gains.k_lateral
    singular = -(1.0 + (c * v_r * ye) ** 2) / (c * v_r)
    for xe in (0.999 * singular, singular, 1.001 * singular, 1.5 * singular, -4.0):
        _, w_lateral = sliding_mode([xe, ye, 0.0], v_r, 0.0, 0.0, gains)
        _, w_left = sliding_mode([xe, ye, 0.05], v_r, 0.0, 0.0, gains)
        _, w_right = sliding_mode([xe, ye, -0.05], v_r, 0.0, 0.0, gains)
        assert math.isfinite(w_lateral) and math.isfinite(w_left) and math.isfinite(w_right)
        assert np.sign(w_lateral) == np.sign(ye)  # reference to the left: turn left
        if ye >= 0.0:
            assert w_left > 0.0  # heading and lateral error both call for a left turn
        if ye <= 0.0:
            assert w_right < 0.0


def test_exactly_singular_point_gives_a_finite_bounded_turn():
    # 1 + dA/dye xe = 1 + 0.5 * (-2) = 0 in exact arithmetic (all three numbers are dyadic)
    v, omega = sliding_mode([-2.0, 0.0, 0.1], 0.5, 0.0, 0.0, DEFAULT)
    assert math.isfinite(v) and math.isfinite(omega)
    # the reaching law and the anticipation 0.5 * 0.5 sin(0.1), divided by the floor 0.5
    expected = (0.5 * 0.5 * math.sin(0.1) + 0.002 * 0.1 / 0.11 + 0.6 * 0.1) / 0.5
    assert omega == pytest.approx(expected, rel=1e-12)


def omega_bound(
    error: tuple[float, float, float], v_r: float, omega_r: float, vr_dot: float, g: ControllerGains
) -> float:
    """|omega| <= (|omega_r| + c|ye||vr'| + c vr^2 + eps2 + k2 |s2|) / floor: |dA/dye| <= c vr,
    |dA/dvr| <= c|ye|, |sin| <= 1 and |s/(|s| + delta)| < 1."""
    _, ye, te = error
    s2 = abs(te) + math.pi / 2.0
    c = g.k_lateral
    numerator = abs(omega_r) + c * abs(ye) * abs(vr_dot) + c * v_r**2 + g.eps2 + g.k2 * s2
    return numerator / g.turn_authority_floor


@settings(max_examples=300, deadline=None)
@given(BOX_ERRORS, REFERENCE_STEP, REFERENCE_TURN, REFERENCE_STEP_CHANGE, accepted_gains())
def test_law_is_finite_bounded_and_its_feedback_turns_toward_the_desired_heading(
    error, v_r, omega_r, vr_dot, gains
):
    v, omega = sliding_mode(error, v_r, omega_r, vr_dot, gains)
    assert math.isfinite(v) and math.isfinite(omega)
    bound = omega_bound(error, v_r, omega_r, vr_dot, gains)
    assert abs(omega) <= bound * (1 + 1e-12)
    xe, ye, _ = error
    assert abs(v) <= bound * abs(ye) + v_r + gains.eps1 + gains.k1 * abs(xe) + 1e-12
    # "toward": the part of the turn the reaching law adds has the sign of s2, the angle from the
    # heading to the desired heading thr + arctan(c vr ye)
    _, omega_ff = sliding_mode(error, v_r, omega_r, vr_dot, replace(gains, k2=0.0, eps2=0.0))
    s2 = error[2] + math.atan(gains.k_lateral * v_r * ye)
    feedback = omega - omega_ff
    demanded = -reaching(s2, gains.k2, gains.eps2, gains.delta2)
    if abs(demanded) > 1e-12 * (1.0 + abs(omega_ff)):  # resolvable against the rest of omega
        assert np.sign(feedback) == np.sign(s2)
    # at most 1/floor times the reaching law's rate; at least that rate when the reference is
    # behind (xe <= 0, where the paper's law amplifies the reaching law), at most it when ahead
    # (the difference of two omegas carries their round-off)
    tol = 4 * np.finfo(float).eps * (abs(omega) + abs(omega_ff))
    assert abs(feedback) <= abs(demanded) / gains.turn_authority_floor * (1 + 1e-9) + tol
    if xe <= 0.0:
        assert abs(feedback) >= abs(demanded) * (1 - 1e-9) - tol
    else:
        assert abs(feedback) <= abs(demanded) * (1 + 1e-9) + tol


@settings(max_examples=200, deadline=None)
@given(BOX_ERRORS, REFERENCE_STEP, accepted_gains())
def test_on_a_straight_reference_the_law_turns_the_way_both_errors_agree_on(error, v_r, gains):
    # A reference driving straight at a constant step: when the heading error and the lateral
    # offset call for a turn the same way (or one of them is zero), the turn goes that way, at
    # every along-track error (the paper's law turns away beyond about 1/(c vr) ahead).
    _, ye, te = error
    assume((te >= 0.0 and ye >= 0.0) or (te <= 0.0 and ye <= 0.0))
    # an error and a reaching law that call for a turn above round-off (no subnormal gains)
    assume(max(abs(te), gains.k_lateral * v_r * abs(ye)) >= 1e-6)
    assume(gains.k2 >= 1e-6 or gains.eps2 >= 1e-9)
    _, omega = sliding_mode(error, v_r, 0.0, 0.0, gains)
    side = np.sign(te) if te != 0.0 else np.sign(ye)
    assert np.sign(omega) == side


@settings(max_examples=150, deadline=None)
@given(BOX_ERRORS, REFERENCE_STEP, REFERENCE_TURN, REFERENCE_STEP_CHANGE, accepted_gains(3.0))
def test_law_is_continuous_in_the_error(error, v_r, omega_r, vr_dot, gains):
    # Lipschitz with a modest constant everywhere in the box, the floor's kink included
    # (the paper's law is unbounded near its singularity)
    h = 1e-7
    base = np.array(sliding_mode(error, v_r, omega_r, vr_dot, gains))
    for i in range(3):
        e = list(error)
        e[i] += h
        moved = np.array(sliding_mode(e, v_r, omega_r, vr_dot, gains))
        assert np.all(np.abs(moved - base) <= 1e3 * h + 1e-12)


@pytest.mark.parametrize("gains", [DEFAULT, CLEAN])
def test_law_is_continuous_across_the_floor(gains):
    v_r, ye, te = 0.72, 0.4, 0.05
    c = gains.k_lateral
    slope = c * v_r / (1.0 + (c * v_r * ye) ** 2)  # d(1 + dA/dye xe)/dxe, by hand
    kink = (gains.turn_authority_floor - 1.0) / slope
    above = np.array(sliding_mode([kink + 1e-9, ye, te], v_r, 0.0, 0.0, gains))
    below = np.array(sliding_mode([kink - 1e-9, ye, te], v_r, 0.0, 0.0, gains))
    np.testing.assert_allclose(above, below, atol=1e-7)


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0), st.floats(-math.pi, math.pi)),
    st.floats(0.0, 2.0),
    st.floats(-0.5, 0.5),
    st.floats(-2.0, 2.0),
    accepted_gains(),
)
def test_law_is_finite_far_outside_the_corridor_too(error, v_r, omega_r, vr_dot, gains):
    v, omega = sliding_mode(error, v_r, omega_r, vr_dot, gains)
    assert math.isfinite(v) and math.isfinite(omega)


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


def test_reverse_is_clamped_to_standstill_without_a_turn_on_the_spot():
    cmd = clamp(-0.3, 0.01, LIMITS, VEHICLE, SLIP)
    assert cmd.v_m_per_step == 0.0
    assert cmd.omega_rad_per_step == 0.0  # turning at v = 0 would counter-rotate the tracks
    assert cmd.saturated
    assert (cmd.wheel_left_rad_per_step, cmd.wheel_right_rad_per_step) == (0.0, 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("slip", [SLIP, Slip(0.35, 0.1), Slip(0.0, 0.0)])
def test_a_short_step_cuts_the_turn_to_the_pivot_and_keeps_the_step(sign, slip):
    # 0.05 m with a 0.05 rad turn: the inner track would have to run at 2v - omega B = -0.01 m
    v, omega = 0.05, sign * 0.05
    assert min(ik_oracle(v, omega, slip)) < 0.0
    cmd = clamp(v, omega, LIMITS, VEHICLE, slip)
    assert cmd.saturated
    assert cmd.v_m_per_step == v
    # the largest turn with the inner track at standstill: omega = 2 v / B
    assert cmd.omega_rad_per_step == pytest.approx(sign * 2 * v / VEHICLE.track_gauge_m, rel=1e-12)
    inner, outer = (
        (cmd.wheel_left_rad_per_step, cmd.wheel_right_rad_per_step)
        if sign > 0
        else (cmd.wheel_right_rad_per_step, cmd.wheel_left_rad_per_step)
    )
    assert inner == pytest.approx(0.0, abs=1e-15)
    assert inner >= 0.0
    outer_oracle = max(ik_oracle(cmd.v_m_per_step, cmd.omega_rad_per_step, slip))
    assert outer == pytest.approx(outer_oracle, rel=1e-12)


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


@settings(max_examples=200, deadline=None)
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
    # no track runs backwards, and the turn never changes its direction
    assert cmd.wheel_left_rad_per_step >= 0.0
    assert cmd.wheel_right_rad_per_step >= 0.0
    assert abs(cmd.omega_rad_per_step) <= 2 * cmd.v_m_per_step / VEHICLE.track_gauge_m * (1 + 1e-12)
    assert cmd.omega_rad_per_step * omega >= 0.0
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
        and min(ik_oracle(v, omega, slip)) >= 0.0
    )
    if inside:
        assert not cmd.saturated
        assert (cmd.v_m_per_step, cmd.omega_rad_per_step) == (v, omega)
    # the pivot rule cuts the turn, not the step: a step the wheels allow at the cut turn is kept
    if 0.0 <= v <= limits.max_step_m:
        pivot = 2 * v / VEHICLE.track_gauge_m
        turn = float(np.clip(omega, -limits.max_turn_rad_per_step, limits.max_turn_rad_per_step))
        turn = float(np.clip(turn, -pivot, pivot))
        if max(ik_oracle(v, turn, slip)) <= wheel_max:
            assert cmd.v_m_per_step == v
            assert cmd.omega_rad_per_step == pytest.approx(turn, rel=1e-12, abs=1e-15)


def test_track_is_the_law_then_the_clamp():
    pose, ref = (0.1, -0.05, 1.5), (0.0, 0.3, 1.55)
    cmd = track(pose, ref, 0.6, 0.01, 0.0, ControllerGains(), LIMITS, VEHICLE, SLIP)
    v, omega = sliding_mode(pose_in_frame(ref, pose), 0.6, 0.01, 0.0, ControllerGains())
    assert cmd == clamp(v, omega, LIMITS, VEHICLE, SLIP)


# --- the law through the clamp: no turn on the spot ---------------------------------------------


def pose_with_error(error: tuple[float, float, float], reference) -> np.ndarray:
    """The pose from which ``reference`` is seen with ``error``: the inverse of
    ``pose_in_frame(reference, pose)``."""
    xe, ye, te = error
    th = reference[2] - te
    c, s = math.cos(th), math.sin(th)
    return np.array([reference[0] - (c * xe - s * ye), reference[1] - (s * xe + c * ye), th])


REFERENCE = (2.0, 5.0, math.pi / 2)  # on the line x = 2, heading +Y


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("gains", [DEFAULT, CLEAN])
@pytest.mark.parametrize("xe", [-4.0, -1.39, -0.5, 0.0, 0.5, 2.0, 4.0])
@pytest.mark.parametrize("ye", [-2.5, -1.0, 0.0, 1.0, 2.5])
def test_a_93_degree_heading_jump_never_counter_rotates_the_tracks(sign, gains, xe, ye):
    error = (xe, ye, sign * math.radians(93.0))
    pose = pose_with_error(error, REFERENCE)
    np.testing.assert_allclose(pose_in_frame(REFERENCE, pose), error, atol=1e-12)
    cmd = track(pose, REFERENCE, 0.72, 0.0, 0.0, gains, LIMITS, VEHICLE, SLIP)
    assert cmd.wheel_left_rad_per_step >= 0.0
    assert cmd.wheel_right_rad_per_step >= 0.0
    # the wheel speeds really drive the commanded (v, omega)
    wl, wr = ik_oracle(cmd.v_m_per_step, cmd.omega_rad_per_step, SLIP)
    assert cmd.wheel_left_rad_per_step == pytest.approx(wl, rel=1e-9, abs=1e-12)
    assert cmd.wheel_right_rad_per_step == pytest.approx(wr, rel=1e-9, abs=1e-12)
    # and a turn, if any, goes the way of the heading error (the reference heading is 93 deg away)
    assert cmd.omega_rad_per_step * sign >= 0.0


@settings(max_examples=300, deadline=None)
@given(
    BOX_ERRORS,
    REFERENCE_STEP,
    REFERENCE_TURN,
    REFERENCE_STEP_CHANGE,
    accepted_gains(3.0),
    st.floats(0.0, 0.6),
    st.floats(0.0, 0.6),
)
def test_commands_over_the_error_box_are_finite_forward_and_keep_the_laws_turn_direction(
    error, v_r, omega_r, vr_dot, gains, slip_l, slip_r
):
    slip = Slip(slip_l, slip_r)
    pose = pose_with_error(error, REFERENCE)
    cmd = track(pose, REFERENCE, v_r, omega_r, vr_dot, gains, LIMITS, VEHICLE, slip)
    values = (
        cmd.v_m_per_step,
        cmd.omega_rad_per_step,
        cmd.wheel_left_rad_per_step,
        cmd.wheel_right_rad_per_step,
    )
    assert all(math.isfinite(x) for x in values)
    assert cmd.wheel_left_rad_per_step >= 0.0
    assert cmd.wheel_right_rad_per_step >= 0.0
    wl, wr = ik_oracle(cmd.v_m_per_step, cmd.omega_rad_per_step, slip)
    assert cmd.wheel_left_rad_per_step == pytest.approx(wl, rel=1e-9, abs=1e-12)
    assert cmd.wheel_right_rad_per_step == pytest.approx(wr, rel=1e-9, abs=1e-12)
    _, omega = sliding_mode(pose_in_frame(REFERENCE, pose), v_r, omega_r, vr_dot, gains)
    assert cmd.omega_rad_per_step * omega >= 0.0


@pytest.mark.parametrize("gains", [DEFAULT, CLEAN])
@pytest.mark.parametrize("e0", [(-2.5, 0.8, 0.0), (-1.39, -0.6, 0.1), (-3.0, 2.0, -0.3)])
def test_from_far_ahead_the_clamped_loop_waits_for_the_reference_and_converges(gains, e0):
    # The clamped law with exact arc steps, the reference driving straight: the paper's law turns
    # away (or divides by zero) on the first step here; this one waits, then closes every error.
    v_r = 0.72
    ref = np.array(REFERENCE)
    pose = pose_with_error(e0, ref)
    limits = CommandLimits(0.8, math.radians(3.0), 1e9)  # step and turn limits only
    lateral = []
    for _ in range(80):
        e = pose_in_frame(ref, pose)
        lateral.append(e[1])
        cmd = track(pose, ref, v_r, 0.0, 0.0, gains, limits, VEHICLE, SLIP)
        # each turn is toward the side the errors agree on, or no turn at all
        agree = (e[1] >= 0.0 and e[2] >= 0.0) or (e[1] <= 0.0 and e[2] <= 0.0)
        if agree and max(abs(e[1]), abs(e[2])) > 1e-6:
            side = np.sign(e[2]) if e[2] != 0.0 else np.sign(e[1])
            assert cmd.omega_rad_per_step * side >= 0.0
        pose = arc_step(pose, cmd.v_m_per_step, cmd.omega_rad_per_step)
        ref = arc_step(ref, v_r, 0.0)
    assert np.all(np.abs(lateral) <= abs(e0[1]) + 0.5)
    np.testing.assert_allclose(pose_in_frame(ref, pose), 0.0, atol=1e-3)
