"""The roadheader model the UKF estimates with: the pose plus the two track slip ratios.

State ``z = (x [m], y [m], theta [rad], slip_left [1], slip_right [1])``; measurement the UWB pose
``(x [m], y [m], theta [rad])``. Noise follows the paper's Table 2 (docs/model.md, "Estimation"):
UWB sigma 3 cm on x and y and 1.5 deg on the heading, and a slip ratio drawn from U[0.1, 0.35] on
each track at every step.

Process-noise model (``process_noise``): the slip states estimate the *mean* slip of each track, a
slowly drifting bias modelled as a random walk of variance ``slip_walk_variance`` per step. The
per-step draw around that mean, of variance ``(0.35 - 0.1)^2 / 12``, is white and reaches the pose
through the step: the pose block of Q is ``J diag(var, var) J^T`` with ``J`` the Jacobian of the
arc step with respect to the two slips at the current estimate and wheel speeds. Both variances are
parameters.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from planner.estimation.ukf import UKFParams, UKFState
from planner.model.units import FloatArray, wrap_angle
from planner.model.vehicle import Slip, Vehicle, arc_step, forward_kinematics, sinc

STATE_DIM = 5
MEASUREMENT_DIM = 3
THETA, SLIP_LEFT, SLIP_RIGHT = 2, 3, 4
MAX_SLIP = 0.95  # [1] upper clip of the slip states in the transition

SLIP_LOW, SLIP_HIGH = 0.1, 0.35  # [1] the paper's per-step slip distribution U[low, high]


def uniform_variance(low: float, high: float) -> float:
    """Variance of U[low, high]: ``(high - low)^2 / 12``.

    >>> uniform_variance(0.0, 1.0) == 1 / 12
    True
    """
    return (high - low) ** 2 / 12.0


SLIP_VARIANCE = uniform_variance(SLIP_LOW, SLIP_HIGH)  # [1] variance of U[0.1, 0.35]
SLIP_WALK_STD = 0.002  # [1/step] default drift of the mean slip
UWB_POSITION_SIGMA_M = 0.03
UWB_HEADING_SIGMA_RAD = math.radians(1.5)

ROADHEADER_UKF = UKFParams(angle_states=(THETA,), angle_measurements=(THETA,))
"""UKF hyper-parameters for this model: SVD root, heading as the angle state and measurement."""

_NO_SLIP = Slip(0.0, 0.0)


def fx(
    state: ArrayLike,
    wheel_left_rad_per_step: float,
    wheel_right_rad_per_step: float,
    vehicle: Vehicle,
) -> FloatArray:
    """One exact arc step with the state's own slips; the slips carry over (random walk).

    Parameters
    ----------
    state : array, shape (..., 5)
    wheel_left_rad_per_step, wheel_right_rad_per_step : float
        Commanded drive-wheel speeds [rad/step].
    vehicle : Vehicle

    Returns
    -------
    array, shape (..., 5)
        Heading wrapped to (-pi, pi]; slips clipped to [0, MAX_SLIP].
    """
    z = np.asarray(state, dtype=float)
    slips = np.clip(z[..., SLIP_LEFT:], 0.0, MAX_SLIP)
    # forward_kinematics is linear in r*w*(1-i): feed it the slipped wheel speeds, batch-wise.
    v, omega = forward_kinematics(
        wheel_left_rad_per_step * (1.0 - slips[..., 0]),
        wheel_right_rad_per_step * (1.0 - slips[..., 1]),
        vehicle,
        _NO_SLIP,
    )
    pose = arc_step(z[..., :SLIP_LEFT], v, omega)
    pose[..., THETA] = wrap_angle(pose[..., THETA])
    return np.concatenate([pose, slips], axis=-1)


def hx(state: ArrayLike) -> FloatArray:
    """The UWB measurement of a state (..., 5): its pose (..., 3)."""
    return np.array(np.asarray(state, dtype=float)[..., :SLIP_LEFT])


def _dsinc(u: FloatArray) -> FloatArray:
    """Derivative of ``sin(u)/u``; its series ``-u/3 + u^3/30`` near 0."""
    small = np.abs(u) < 1e-4
    safe = np.where(small, 1.0, u)
    d: FloatArray = np.where(small, -u / 3.0 + u**3 / 30.0, (np.cos(safe) - sinc(safe)) / safe)
    return d


def slip_jacobian(
    state: ArrayLike,
    wheel_left_rad_per_step: float,
    wheel_right_rad_per_step: float,
    vehicle: Vehicle,
) -> FloatArray:
    """Jacobian (3, 2) of the next pose ``(x, y, theta)`` with respect to ``(slip_left,
    slip_right)`` for one step from ``state`` (5,), by the chain rule through ``(v, omega)``."""
    z = np.asarray(state, dtype=float)
    r, B = vehicle.wheel_radius_m, vehicle.track_gauge_m
    wl, wr = wheel_left_rad_per_step, wheel_right_rad_per_step
    slips = np.clip(z[SLIP_LEFT:], 0.0, MAX_SLIP)
    v, omega = forward_kinematics(wl * (1.0 - slips[0]), wr * (1.0 - slips[1]), vehicle, _NO_SLIP)
    half = omega / 2.0
    mid = z[THETA] + half
    s = sinc(half)
    chord = v * s
    d_pose_d_v = np.array([s * np.cos(mid), s * np.sin(mid), 0.0])
    d_chord_d_omega = v * _dsinc(half) / 2.0
    d_pose_d_omega = np.array(
        [
            d_chord_d_omega * np.cos(mid) - chord * np.sin(mid) / 2.0,
            d_chord_d_omega * np.sin(mid) + chord * np.cos(mid) / 2.0,
            1.0,
        ]
    )
    d_vw_d_slip = np.array([[-r * wl / 2.0, -r * wr / 2.0], [r * wl / B, -r * wr / B]])  # (2, 2)
    J: FloatArray = np.stack([d_pose_d_v, d_pose_d_omega], axis=1) @ d_vw_d_slip
    return J


def process_noise(
    state: ArrayLike,
    wheel_left_rad_per_step: float,
    wheel_right_rad_per_step: float,
    vehicle: Vehicle,
    *,
    slip_variance: float = SLIP_VARIANCE,
    slip_walk_variance: float = SLIP_WALK_STD**2,
) -> FloatArray:
    """Process noise Q (5, 5) of one step (see the module docstring).

    Parameters
    ----------
    slip_variance : float
        Variance [1] of the per-step slip draw around its mean, on each track.
    slip_walk_variance : float
        Random-walk variance [1/step] of the slip states (the mean slip).
    """
    J = slip_jacobian(state, wheel_left_rad_per_step, wheel_right_rad_per_step, vehicle)
    Q = np.zeros((STATE_DIM, STATE_DIM))
    Q[:SLIP_LEFT, :SLIP_LEFT] = slip_variance * (J @ J.T)
    Q[SLIP_LEFT:, SLIP_LEFT:] = slip_walk_variance * np.eye(2)
    return Q


def measurement_noise(
    position_sigma_m: float = UWB_POSITION_SIGMA_M,
    heading_sigma_rad: float = UWB_HEADING_SIGMA_RAD,
) -> FloatArray:
    """UWB noise R (3, 3) = diag(0.03^2, 0.03^2, radians(1.5)^2) by default."""
    return np.diag([position_sigma_m**2, position_sigma_m**2, heading_sigma_rad**2])


def default_noise(
    state: ArrayLike,
    wheel_left_rad_per_step: float,
    wheel_right_rad_per_step: float,
    vehicle: Vehicle,
    *,
    slip_low: float = SLIP_LOW,
    slip_high: float = SLIP_HIGH,
    slip_walk_std: float = SLIP_WALK_STD,  # [1/step]
    position_sigma_m: float = UWB_POSITION_SIGMA_M,
    heading_sigma_rad: float = UWB_HEADING_SIGMA_RAD,
) -> tuple[FloatArray, FloatArray]:
    """The paper's Table 2 noise for one step: ``(Q (5, 5), R (3, 3))``.

    The per-step slip variance is that of U[slip_low, slip_high] (``uniform_variance``).
    """
    Q = process_noise(
        state,
        wheel_left_rad_per_step,
        wheel_right_rad_per_step,
        vehicle,
        slip_variance=uniform_variance(slip_low, slip_high),
        slip_walk_variance=slip_walk_std**2,
    )
    return Q, measurement_noise(position_sigma_m, heading_sigma_rad)


def initial_belief(
    pose: ArrayLike,
    slip: Slip | None = None,
    *,
    position_sigma_m: float = UWB_POSITION_SIGMA_M,
    heading_sigma_rad: float = UWB_HEADING_SIGMA_RAD,
    slip_variance: float = SLIP_VARIANCE,
) -> UKFState:
    """A first belief from one UWB pose (3,) and a slip guess (the planning slip by default)."""
    guess = slip or Slip()
    p = np.asarray(pose, dtype=float)
    x = np.array([p[0], p[1], float(wrap_angle(p[2])), guess.left, guess.right])
    pose_var = [position_sigma_m**2, position_sigma_m**2, heading_sigma_rad**2]
    P = np.diag([*pose_var, slip_variance, slip_variance])
    return UKFState(x, P, 0)
