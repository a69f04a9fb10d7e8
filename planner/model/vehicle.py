"""Vehicle parameters and tracked-vehicle kinematics with slip (the paper's eq. 1-2).

Units: the planner works in per-step units, ``v`` in m/step and ``omega`` in rad/step, with the
controls held over a step of ``step_duration_s`` seconds. Wheel speeds leave in rad/s and rpm.
The exact arc update uses the sinc form of docs/model.md ("The arc step").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from planner.model._checks import in_range
from planner.model.errors import InvalidParameter
from planner.model.units import FloatArray

RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)  # [rpm per rad/s]
NOMINAL_SLIP = 0.225  # [1] planning slip of each track: the mean of the paper's U[0.1, 0.35]

VEHICLE_RANGES: dict[str, tuple[float, float]] = {
    "length_m": (1.0, 100.0),  # [m]
    "width_m": (0.5, 20.0),  # [m]
    "reference_from_front_m": (0.0, 100.0),  # [m], and at most length_m
    "track_gauge_m": (0.1, 20.0),  # [m], and at most width_m
    "wheel_radius_m": (0.01, 5.0),  # [m]
    "max_wheel_speed_rpm": (1e-4, 1e3),  # [rpm]
}
"""Physical range ``(lo, hi)`` of every ``Vehicle`` field, bounds included: any tracked machine
from a compact loader to the largest roadheaders fits with a wide margin. Outside them the model
loses meaning (a subnormal track gauge turns ``omega = .../B`` into overflow), so a request is
refused naming the field; the wire schema states the same ranges."""


@dataclass(frozen=True)
class Vehicle:
    """Body and drive of an EBZ-class boom roadheader (defaults, not measurements)."""

    length_m: float = 10.0
    """Body length L, front to rear."""
    width_m: float = 2.8
    """Body width W."""
    reference_from_front_m: float = 5.0
    """Distance a from the front to the reference point P (steering centre on the centre line)."""
    track_gauge_m: float = 2.2
    """Track gauge B, the distance between the track centres."""
    wheel_radius_m: float = 0.30
    """Drive-wheel radius r."""
    max_wheel_speed_rpm: float = 0.15
    """Drive-wheel speed limit |w| [rpm]; 0.8 m/step with a 3 deg/step turn at 0.225 slip needs
    about 0.12 rpm at the default 300 s step."""

    def __post_init__(self) -> None:
        for name, (lo, hi) in VEHICLE_RANGES.items():
            in_range(f"vehicle.{name}", getattr(self, name), lo, hi)
        if self.reference_from_front_m > self.length_m:
            raise InvalidParameter(
                "vehicle.reference_from_front_m",
                f"must be in [0.0, {self.length_m}] (at most the length), "
                f"got {self.reference_from_front_m!r}",
            )
        if self.track_gauge_m > self.width_m:
            raise InvalidParameter(
                "vehicle.track_gauge_m",
                f"track gauge {self.track_gauge_m} m exceeds body width {self.width_m} m",
            )

    @property
    def rear_from_reference_m(self) -> float:
        """Distance L - a from P back to the rear."""
        return self.length_m - self.reference_from_front_m


@dataclass(frozen=True)
class Slip:
    """Slip ratio of each track: slip speed / traction speed, 0 <= i < 1."""

    left: float = NOMINAL_SLIP
    """Left-track slip ratio iL."""
    right: float = NOMINAL_SLIP
    """Right-track slip ratio iR."""

    def __post_init__(self) -> None:
        in_range("slip.left", self.left, 0.0, 1.0, hi_open=True)
        in_range("slip.right", self.right, 0.0, 1.0, hi_open=True)


@dataclass(frozen=True)
class WheelSpeeds:
    """Drive-wheel angular speeds of one step."""

    left_rad_s: float
    right_rad_s: float

    @property
    def left_rpm(self) -> float:
        return self.left_rad_s * RAD_S_TO_RPM

    @property
    def right_rpm(self) -> float:
        return self.right_rad_s * RAD_S_TO_RPM


def forward_kinematics(
    wheel_left: ArrayLike, wheel_right: ArrayLike, vehicle: Vehicle, slip: Slip
) -> tuple[FloatArray, FloatArray]:
    """Body velocity from wheel speeds: ``v = r(wL(1-iL) + wR(1-iR))/2``, ``omega = r(...)/B``.

    Any time base: wheels in rad/X give ``v`` in m/X and ``omega`` in rad/X.

    >>> v, w = forward_kinematics(1.0, 1.0, Vehicle(), Slip(0.0, 0.0))
    >>> float(v), float(w)
    (0.3, 0.0)
    """
    r, B = vehicle.wheel_radius_m, vehicle.track_gauge_m
    left = r * np.asarray(wheel_left, dtype=float) * (1.0 - slip.left)
    right = r * np.asarray(wheel_right, dtype=float) * (1.0 - slip.right)
    return (left + right) / 2.0, (right - left) / B


def inverse_kinematics(
    v: ArrayLike, omega: ArrayLike, vehicle: Vehicle, slip: Slip
) -> tuple[FloatArray, FloatArray]:
    """Wheel speeds that give body velocity ``(v, omega)`` under ``slip`` (left turn positive).

    ``wL = (2v - omega*B) / (2r(1-iL))``, ``wR = (2v + omega*B) / (2r(1-iR))``.
    """
    r, B = vehicle.wheel_radius_m, vehicle.track_gauge_m
    v_arr = np.asarray(v, dtype=float)
    w_arr = np.asarray(omega, dtype=float)
    left = (2.0 * v_arr - w_arr * B) / (2.0 * r * (1.0 - slip.left))
    right = (2.0 * v_arr + w_arr * B) / (2.0 * r * (1.0 - slip.right))
    return left, right


def wheel_speeds(
    v_m_per_step: float, omega_rad_per_step: float, vehicle: Vehicle, slip: Slip, step_s: float
) -> WheelSpeeds:
    """Wheel speeds [rad/s] that drive one step of ``(v, omega)`` lasting ``step_s`` seconds."""
    left, right = inverse_kinematics(
        v_m_per_step / step_s, omega_rad_per_step / step_s, vehicle, slip
    )
    return WheelSpeeds(float(left), float(right))


def max_wheel_speed_rad_per_step(vehicle: Vehicle, step_s: float) -> float:
    """The wheel-speed limit expressed in rad/step."""
    return vehicle.max_wheel_speed_rpm / RAD_S_TO_RPM * step_s


def within_wheel_limit(
    v: float, omega: float, wheel_left: float, wheel_right: float, wheel_max: float
) -> tuple[float, float, float, float]:
    """``(v, omega, wheel_left, wheel_right)`` scaled down together until the faster wheel runs
    at ``wheel_max`` [rad/step], or unchanged when both are within it.

    Wheel speeds are linear in ``(v, omega)`` for a given slip, so one factor brings both
    wheels within the limit and keeps the curvature ``omega / v`` and each wheel's sign.

    >>> within_wheel_limit(1.0, 0.5, 2.0, 4.0, 2.0)
    (0.5, 0.25, 1.0, 2.0)
    """
    peak = max(abs(wheel_left), abs(wheel_right))
    if peak <= wheel_max:
        return v, omega, wheel_left, wheel_right
    return (
        v * wheel_max / peak,
        omega * wheel_max / peak,
        wheel_left * wheel_max / peak,
        wheel_right * wheel_max / peak,
    )


def longest_step_m(
    omega_rad_per_step: ArrayLike, vehicle: Vehicle, slip: Slip, wheel_max_rad_per_step: float
) -> FloatArray:
    """Longest step [m/step] with turn ``omega`` whose wheel speeds stay within the limit.

    From ``|2v -+ omega B| <= 2 r (1 - i) w_max`` on each track:
    ``v <= min(r(1-iL) w_max + omega B/2, r(1-iR) w_max - omega B/2)`` (may be negative when the
    turn alone exceeds the limit).
    """
    w = np.asarray(omega_rad_per_step, dtype=float)
    r, half_b = vehicle.wheel_radius_m, vehicle.track_gauge_m / 2.0
    left = r * (1.0 - slip.left) * wheel_max_rad_per_step + w * half_b
    right = r * (1.0 - slip.right) * wheel_max_rad_per_step - w * half_b
    return np.minimum(left, right)


def sinc(u: ArrayLike) -> FloatArray:
    """``sin(u)/u`` with the removable singularity at 0 (numpy's sinc is normalised by pi).

    >>> float(sinc(0.0))
    1.0
    """
    return np.sinc(np.asarray(u, dtype=float) / np.pi)


def arc_step(pose: ArrayLike, v: ArrayLike, omega: ArrayLike) -> FloatArray:
    """Exact pose after driving ``v`` along an arc that turns by ``omega`` (sinc form).

    Parameters
    ----------
    pose : array, shape (..., 3)
        ``(x [m], y [m], theta [rad])``.
    v, omega : arrays broadcastable to ``pose[..., 0]``
        Arc length [m] and heading change [rad] of the step.

    Returns
    -------
    array, shape (..., 3)

    >>> arc_step([0.0, 0.0, 0.0], 1.0, 0.0).tolist()
    [1.0, 0.0, 0.0]
    """
    p = np.asarray(pose, dtype=float)
    v_arr = np.asarray(v, dtype=float)
    w_arr = np.asarray(omega, dtype=float)
    chord = v_arr * sinc(w_arr / 2.0)
    mid = p[..., 2] + w_arr / 2.0
    return np.stack(
        np.broadcast_arrays(
            p[..., 0] + chord * np.cos(mid), p[..., 1] + chord * np.sin(mid), p[..., 2] + w_arr
        ),
        axis=-1,
    )


def rollout(start: ArrayLike, v: ArrayLike, omega: ArrayLike) -> FloatArray:
    """Poses after each step of controls ``v[k], omega[k]``, start included: shape (n+1, 3)."""
    v_arr = np.atleast_1d(np.asarray(v, dtype=float))
    w_arr = np.atleast_1d(np.asarray(omega, dtype=float))
    x0, y0, th0 = np.asarray(start, dtype=float)
    # np.add.accumulate adds in order, so these are bit for bit the step-by-step arc_step sums
    theta = np.add.accumulate(np.concatenate([[th0], w_arr]))
    chord = v_arr * sinc(w_arr / 2.0)
    mid = theta[:-1] + w_arr / 2.0
    x = np.add.accumulate(np.concatenate([[x0], chord * np.cos(mid)]))
    y = np.add.accumulate(np.concatenate([[y0], chord * np.sin(mid)]))
    return np.stack([x, y, theta], axis=1)


def subposes(start: ArrayLike, v: ArrayLike, omega: ArrayLike, per_step: int) -> FloatArray:
    """Poses at ``per_step`` equal fractions of every step, start included.

    Returns shape (n*per_step + 1, 3); row ``k*per_step`` is the pose before step k.
    """
    if per_step < 1:
        raise InvalidParameter("per_step", f"must be >= 1, got {per_step}")
    v_arr = np.atleast_1d(np.asarray(v, dtype=float))
    w_arr = np.atleast_1d(np.asarray(omega, dtype=float))
    if v_arr.size == 0:
        return np.asarray(start, dtype=float).reshape(1, 3)
    step_starts = rollout(start, v_arr, w_arr)[:-1]  # (n, 3)
    frac = np.arange(1, per_step + 1) / per_step  # (m,)
    inner = arc_step(
        step_starts[:, None, :], v_arr[:, None] * frac[None, :], w_arr[:, None] * frac[None, :]
    )  # (n, m, 3)
    return np.concatenate([step_starts[:1], inner.reshape(-1, 3)], axis=0)


CORNERS = ("front_left", "rear_left", "rear_right", "front_right")


def body_points(poses: ArrayLike, vehicle: Vehicle) -> dict[str, FloatArray]:
    """Reference, head, rear and the four corners at every pose; each of shape (..., 2).

    Corners are named ``front_left``, ``rear_left``, ``rear_right``, ``front_right``: a
    counter-clockwise ring in that order (see ``CORNERS``).
    """
    p = np.asarray(poses, dtype=float)
    u = np.stack([np.cos(p[..., 2]), np.sin(p[..., 2])], axis=-1)
    n = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    ref = p[..., :2]
    head = ref + vehicle.reference_from_front_m * u
    rear = ref - vehicle.rear_from_reference_m * u
    half = vehicle.width_m / 2.0 * n
    return {
        "reference": ref,
        "head": head,
        "rear": rear,
        "front_left": head + half,
        "rear_left": rear + half,
        "rear_right": rear - half,
        "front_right": head - half,
    }
