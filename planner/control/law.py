"""Tracking control: the backstepping sliding-mode law on the pose error (the paper's section 4).

Per-step units throughout: ``v`` [m/step], ``omega`` [rad/step], gains per step. The error is
taken in the vehicle frame between the current pose and the reference pose at the start of the
step; the reference then moves by its own ``(v_r, omega_r)`` over the step, so a gain ``k < 1``
removes the fraction ``k`` of an error per step without overshoot (docs/tracking.md).

    xe = cos(th)(xr - x) + sin(th)(yr - y),  ye = -sin(th)(xr - x) + cos(th)(yr - y)
    te = wrap(thr - th),  s1 = xe,  s2 = te + alpha,  alpha = arctan(c vr ye)  (c = 1: the paper)
    D     = max(1 + dA/dye xe, D_min)                      (the turn authority, floored)
    omega = (omega_r + dA/dvr vr' + dA/dye vr sin(te) + eps2 s2/(|s2|+delta2) + k2 s2) / D
    v     = omega ye + vr cos(te) + eps1 s1/(|s1|+delta1) + k1 s1

``1 + dA/dye xe`` is the turn authority, the share of a commanded turn that reaches s2
(``s2' = N - (1 + dA/dye xe) omega``). It falls to zero when the vehicle runs ahead of the
reference by about 1/(c vr) (1.39 m with the default gains at 0.72 m/step), where the paper's law
divides by zero, and beyond that point the paper's law turns away from the reference. Above the
floor ``D_min`` (``ControllerGains.turn_authority_floor``, never reached in the standard
scenarios) the law is the paper's; below it the turn keeps the sign of s2 and stays bounded, while
the along channel (v) waits for the reference (docs/tracking.md, "No singularity").

The commands are clamped to the plan's limits (step length, turn, wheel speed) and turned into
wheel speeds with the *estimated* slip, which compensates the slip bias. Forward only: the turn is
limited so that neither track runs backwards (no turn on the spot, which the machine cannot do in
rock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from planner.model._checks import in_range
from planner.model.errors import InvalidParameter
from planner.model.units import FloatArray, wrap_angle
from planner.model.vehicle import Slip, Vehicle, inverse_kinematics, within_wheel_limit


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the sliding-mode law, per step (defaults tuned by ``roadheader tune``)."""

    k1: float = 0.6
    """Proportional gain on the along-track error s1 = xe [1/step], 0 <= k1 < 1."""
    k2: float = 0.6
    """Proportional gain on s2 = te + arctan(vr ye) [1/step], 0 <= k2 < 1."""
    eps1: float = 0.01
    """Reaching-law amplitude on s1 [m/step]."""
    eps2: float = 0.002
    """Reaching-law amplitude on s2 [rad/step]."""
    delta1: float = 0.05
    """Boundary layer of the saturated sign on s1 [m]."""
    delta2: float = 0.01
    """Boundary layer of the saturated sign on s2 [rad]."""
    k_lateral: float = 1.0
    """Lateral gain c in alpha = arctan(c vr ye) [1/m]; 1 is the paper's law."""
    turn_authority_floor: float = 0.5
    """Floor D_min on the turn authority 1 + dA/dye xe [-], 0 < D_min <= 1: the law divides by
    at least this, so the reaching part of the turn is at most 1/D_min times the reaching law's
    and keeps the sign of s2 (docs/tracking.md, "No singularity")."""

    def __post_init__(self) -> None:
        in_range("controller.k1_per_step", self.k1, 0.0, 1.0, hi_open=True)
        in_range("controller.k2_per_step", self.k2, 0.0, 1.0, hi_open=True)
        in_range("controller.eps1_m_per_step", self.eps1, 0.0, 1.0)
        in_range("controller.eps2_deg_per_step", self.eps2, 0.0, 0.1)
        in_range("controller.delta1_m", self.delta1, 1e-6, 10.0)
        in_range("controller.delta2_deg", self.delta2, 1e-6, 1.0)
        in_range("controller.k_lateral_per_m", self.k_lateral, 0.0, 100.0)
        in_range("controller.turn_authority_floor", self.turn_authority_floor, 1e-3, 1.0)
        # Near s = 0 one step removes (k + eps/delta) s: above 1 it overshoots, and the
        # discrete loop oscillates (docs/tracking.md, "Discrete steps").
        for i, (k, eps, delta) in enumerate(
            ((self.k1, self.eps1, self.delta1), (self.k2, self.eps2, self.delta2)), start=1
        ):
            if k + eps / delta >= 1.0:
                raise InvalidParameter(
                    f"controller.k{i}_per_step",
                    f"k{i} + eps{i}/delta{i} = {k + eps / delta:.3f} must stay below 1 "
                    "(one step would overshoot)",
                )


@dataclass(frozen=True)
class CommandLimits:
    """What a tracking command may ask of the machine."""

    max_step_m: float  # [m/step]
    max_turn_rad_per_step: float  # [rad/step]
    max_wheel_rad_per_step: float  # [rad/step]


@dataclass(frozen=True)
class Command:
    """One step's command: body motion and the wheel speeds that should produce it."""

    v_m_per_step: float
    omega_rad_per_step: float
    wheel_left_rad_per_step: float
    wheel_right_rad_per_step: float
    saturated: bool
    """True when a limit cut the command of the control law."""


def pose_in_frame(pose: ArrayLike, frame: ArrayLike) -> FloatArray:
    """``pose`` seen from ``frame``, both (x [m], y [m], theta [rad]): ``(along [m], lateral
    [m], heading [rad])`` in ``frame``'s body axes, lateral > 0 to its left.

    The control law's error is the reference seen from the vehicle,
    ``(xe, ye, te) = pose_in_frame(reference, pose)``; the tracker's error is the estimate seen
    from the reference, ``pose_in_frame(estimate, reference)`` (along > 0: ahead of schedule).

    >>> pose_in_frame([1.0, 2.0, 0.5], [0.0, 0.0, 0.0]).tolist()
    [1.0, 2.0, 0.5]
    """
    p = np.asarray(pose, dtype=float)
    f = np.asarray(frame, dtype=float)
    dx, dy = p[0] - f[0], p[1] - f[1]
    c, s = math.cos(f[2]), math.sin(f[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(p[2] - f[2]))])


def sliding_mode(
    error: ArrayLike, v_r: float, omega_r: float, vr_dot: float, gains: ControllerGains
) -> tuple[float, float]:
    """The unclamped control law: ``(v [m/step], omega [rad/step])`` (omega first, as derived).

    Parameters
    ----------
    error : array, shape (3,)
        ``(xe [m], ye [m], te [rad])``: the reference seen from the vehicle,
        ``pose_in_frame(reference, pose)``.
    v_r, omega_r : float
        The reference's step [m/step] and turn [rad/step].
    vr_dot : float
        Change of ``v_r`` from the previous step [m/step/step].
    gains : ControllerGains

    Returns
    -------
    (v, omega) : tuple of float
        Finite and continuous in the error; no division can reach zero (``q >= 1``,
        ``D >= D_min``).

    Notes
    -----
    *Toward the reference.* ``thr + alpha`` is the desired heading: the reference heading turned
    by ``alpha = arctan(c vr ye)`` toward the side the reference lies on, so ``s2`` is the angle
    from the vehicle's heading to it. The reaching part of the turn, the difference between this
    law and the same law with ``k2 = eps2 = 0``, is ``(eps2 s2/(|s2|+delta2) + k2 s2) / D`` with
    ``D >= D_min > 0``: it has the sign of ``s2`` (turns toward the desired heading) for every
    error, and is at most ``1/D_min`` times the reaching law. Where ``1 + dA/dye xe >= D_min`` the
    law is the paper's exactly and makes ``s2' = -eps2 s2/(|s2|+delta2) - k2 s2``.

    >>> sliding_mode([0.0, 0.0, 0.0], 0.7, 0.01, 0.0, ControllerGains())
    (0.7, 0.01)
    """
    xe, ye, te = (float(e) for e in np.asarray(error, dtype=float))
    g = gains
    c = g.k_lateral
    u = c * v_r * ye
    q = 1.0 + u * u  # >= 1
    da_dye, da_dvr = c * v_r / q, c * ye / q  # alpha = arctan(c vr ye)
    s1, s2 = xe, te + math.atan(u)
    # s2' = N - (1 + dA/dye xe) omega; ahead of the reference the factor reaches 0 (see above)
    authority = max(1.0 + da_dye * xe, g.turn_authority_floor)
    omega = (
        omega_r
        + da_dvr * vr_dot
        + da_dye * v_r * math.sin(te)
        + g.eps2 * s2 / (abs(s2) + g.delta2)
        + g.k2 * s2
    ) / authority
    v = omega * ye + v_r * math.cos(te) + g.eps1 * s1 / (abs(s1) + g.delta1) + g.k1 * s1
    return v, omega


def clamp(v: float, omega: float, limits: CommandLimits, vehicle: Vehicle, slip: Slip) -> Command:
    """Clamp a command to the limits and convert it to wheel speeds with ``slip``.

    In this order: forward only (0 <= v <= max step); |omega| <= max turn; |omega| <= 2 v / B, so
    that neither track runs backwards (both wheel speeds >= 0: the machine cannot turn on the
    spot in rock), which keeps v and cuts the turn; and when a wheel would exceed its limit both v
    and omega are scaled down together, keeping the curvature (and so the two wheels' signs).

    >>> from planner.model.vehicle import Slip, Vehicle
    >>> cmd = clamp(0.0, 0.05, CommandLimits(0.8, 0.05, 10.0), Vehicle(), Slip())
    >>> cmd.omega_rad_per_step, cmd.saturated
    (0.0, True)
    """
    v_c = min(max(v, 0.0), limits.max_step_m)
    w_c = min(max(omega, -limits.max_turn_rad_per_step), limits.max_turn_rad_per_step)
    pivot = 2.0 * v_c / vehicle.track_gauge_m  # [rad/step] the inner track stands still
    w_c = min(max(w_c, -pivot), pivot)
    wl, wr = (float(w) for w in inverse_kinematics(v_c, w_c, vehicle, slip))
    # At |omega| = 2v/B the inner wheel is 0 up to one rounding of 2v - omega B
    wl, wr = max(wl, 0.0), max(wr, 0.0)
    v_c, w_c, wl, wr = within_wheel_limit(v_c, w_c, wl, wr, limits.max_wheel_rad_per_step)
    saturated = not (
        math.isclose(v_c, v, abs_tol=1e-12) and math.isclose(w_c, omega, abs_tol=1e-12)
    )
    return Command(v_c, w_c, wl, wr, saturated)


def track(
    pose: ArrayLike,
    reference: ArrayLike,
    v_r: float,
    omega_r: float,
    vr_dot: float,
    gains: ControllerGains,
    limits: CommandLimits,
    vehicle: Vehicle,
    slip: Slip,
) -> Command:
    """The command for one step from the (estimated) pose and the step's reference."""
    v, omega = sliding_mode(pose_in_frame(reference, pose), v_r, omega_r, vr_dot, gains)
    return clamp(v, omega, limits, vehicle, slip)
