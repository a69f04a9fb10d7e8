"""Measurement gates: is a UWB pose plausible before the tracker fuses it? (docs/tracking.md)

Pure checks of one measured pose ``z = (x [m], y [m], theta [rad])``:

- **corridor**: the pose's lateral offset from the centre line beyond the corridor's half width
  plus ``corridor_margin_m``. The machine cannot be there; the session holds at once.
- **start** (the first measurement, before the filter exists): within ``start_radius_m`` and
  ``start_heading_tolerance_rad`` of the plan's start.
- **physical** (every later measurement): against the predicted pose ``p`` with covariance ``C``
  (predicted pose plus measurement noise), the machine moves at most one step length and turns at
  most the turn limit beyond the prediction, plus ``noise_sigmas`` standard deviations:
  ``|z_xy - p_xy| <= max_step_m + k sqrt(lambda_max(C_xy))`` and
  ``|wrap(z_theta - p_theta)| <= max_turn + k sqrt(C_theta)``.
- **innovation** (with the SVD-UKF): ``d^2 = y^T S^-1 y`` of the filter's innovation against the
  chi-square quantile with 3 degrees of freedom at ``innovation_probability``.

``chi2_quantile`` needs no scipy: the chi-square survival function of an integer number of
degrees of freedom has a closed form (the regularised upper incomplete gamma function of an integer
or half-integer order), inverted by bisection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from planner.estimation.ukf import Innovation, mahalanobis
from planner.model._checks import in_range
from planner.model.errors import InvalidParameter
from planner.model.roadway import Roadway
from planner.model.units import FloatArray, wrap_angle

RejectReason = Literal[
    "outside-corridor", "far-from-start", "step-length", "turn", "innovation", "holding"
]
"""Why a measurement was not fused (``MeasurementCheck.reason``)."""


@dataclass(frozen=True)
class GateConfig:
    """How a measurement is checked before it is fused, and when the session holds."""

    innovation_gate: bool = True
    """Whether the SVD-UKF's innovation is gated (the physical gates always apply)."""
    innovation_probability: float = 0.9999
    """Probability of the chi-square (3 dof) quantile the squared Mahalanobis distance of the
    innovation is checked against [1]: 0.9999 rejects one good pose in 10 000."""
    noise_sigmas: float = 4.0
    """Standard deviations of noise the physical gate allows beyond a step and a turn [1]."""
    corridor_margin_m: float = 2.0
    """A pose farther than this beyond the corridor's edge sends the session to holding [m]."""
    start_radius_m: float = 15.0
    """The first pose must lie within this distance of the plan's start [m]."""
    start_heading_tolerance_rad: float = math.radians(45.0)
    """... and its heading within this angle of the start heading [rad]."""
    max_consecutive_rejections: int = 3
    """Rejected poses in a row after which the session holds [1]."""

    def __post_init__(self) -> None:
        if not isinstance(self.innovation_gate, bool):
            raise InvalidParameter("gate.innovation_gate", "must be true or false")
        in_range("gate.innovation_probability", self.innovation_probability, 0.5, 1.0 - 1e-12)
        in_range("gate.noise_sigmas", self.noise_sigmas, 1.0, 100.0)
        in_range("gate.corridor_margin_m", self.corridor_margin_m, 0.0, 1000.0)
        in_range("gate.start_radius_m", self.start_radius_m, 0.0, 10000.0)
        in_range("gate.start_heading_tolerance_deg", self.start_heading_tolerance_rad, 0.0, math.pi)
        n = self.max_consecutive_rejections
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 1000:
            raise InvalidParameter(
                "gate.max_consecutive_rejections", f"must be an integer in [1, 1000], got {n!r}"
            )

    @property
    def innovation_threshold(self) -> float:
        """The squared Mahalanobis distance above which the innovation is rejected [1]."""
        return chi2_quantile(self.innovation_probability, 3)


@dataclass(frozen=True)
class MeasurementCheck:
    """The verdict on one measurement."""

    accepted: bool
    """Whether the pose was fused (or, without a filter, taken as the estimate)."""
    reason: RejectReason | None = None
    """Why not; None when accepted."""
    detail: str | None = None
    """The numbers behind the verdict, for people."""
    mahalanobis: float | None = None
    """Mahalanobis distance of the filter's innovation [1]; None without one."""
    hold: bool = False
    """The pose is one the machine cannot be at: hold at once."""


ACCEPTED = MeasurementCheck(True)


# --- the chi-square distribution ----------------------------------------------------------------


def chi2_sf(x: float, dof: int) -> float:
    """Survival function ``P(X > x)`` of the chi-square distribution, integer ``dof`` >= 1.

    With ``t = x/2`` it is the regularised upper incomplete gamma function ``Q(dof/2, t)``:
    ``exp(-t) sum_{j < dof/2} t^j / j!`` for an even ``dof``, and
    ``erfc(sqrt t) + exp(-t) sum_{j < (dof-1)/2} t^(j+1/2) / Gamma(j+3/2)`` for an odd one.

    >>> round(chi2_sf(7.814727903251178, 3), 12)
    0.05
    """
    if isinstance(dof, bool) or not isinstance(dof, int) or dof < 1:
        raise InvalidParameter("dof", f"must be an integer >= 1, got {dof!r}")
    if x <= 0.0:
        return 1.0
    t = x / 2.0
    if dof % 2 == 0:
        terms = (j * math.log(t) - math.lgamma(j + 1.0) for j in range(dof // 2))
        return min(1.0, sum(math.exp(a - t) for a in terms))
    terms = ((j + 0.5) * math.log(t) - math.lgamma(j + 1.5) for j in range((dof - 1) // 2))
    return min(1.0, math.erfc(math.sqrt(t)) + sum(math.exp(a - t) for a in terms))


@lru_cache(maxsize=64)
def chi2_quantile(probability: float, dof: int) -> float:
    """The ``x`` with ``P(X <= x) = probability`` for a chi-square ``X`` with ``dof`` degrees.

    Bisection on ``chi2_sf`` (monotone), to a relative width of 1e-13.

    >>> round(chi2_quantile(0.95, 3), 6)
    7.814728
    """
    if not 0.0 < probability < 1.0:
        raise InvalidParameter("probability", f"must be in (0, 1), got {probability!r}")
    tail = 1.0 - probability
    lo, hi = 0.0, max(1.0, 2.0 * dof)
    while chi2_sf(hi, dof) > tail:
        lo, hi = hi, 2.0 * hi
    while hi - lo > 1e-13 * hi:
        mid = 0.5 * (lo + hi)
        if chi2_sf(mid, dof) > tail:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --- the gates ----------------------------------------------------------------------------------


def corridor_excess_m(z: ArrayLike, roadway: Roadway) -> float:
    """How far the pose lies beyond the corridor's edge [m] (<= 0 inside the corridor).

    ``d`` is the offset from the closest point of the centre line (``Roadway.to_road``), so on
    a roadway with bends the corridor curves with the line.

    >>> corridor_excess_m([0.8, 0.0, 1.6], Roadway())  # 1.2 m left of x = 2, 2.5 m half width
    -1.3
    """
    d = float(roadway.to_road(np.asarray(z, dtype=float)[:2])[1])
    return round(abs(d) - roadway.half_width_m, 12)


def _corridor(z: FloatArray, roadway: Roadway, config: GateConfig) -> MeasurementCheck | None:
    excess = corridor_excess_m(z, roadway)
    if excess <= config.corridor_margin_m:
        return None
    return MeasurementCheck(
        False,
        "outside-corridor",
        f"the pose is {excess:.2f} m beyond the corridor's edge (margin "
        f"{config.corridor_margin_m:.2f} m): the machine cannot be there",
        hold=True,
    )


def check_first(
    z: ArrayLike, plan_start: ArrayLike, roadway: Roadway, config: GateConfig
) -> MeasurementCheck:
    """Gate the first pose of a session (no prediction yet): corridor, then the plan's start."""
    zz = np.asarray(z, dtype=float)
    s = np.asarray(plan_start, dtype=float)
    outside = _corridor(zz, roadway, config)
    if outside is not None:
        return outside
    dist = float(np.hypot(*(zz[:2] - s[:2])))
    turn = abs(float(wrap_angle(zz[2] - s[2])))
    if dist > config.start_radius_m or turn > config.start_heading_tolerance_rad:
        return MeasurementCheck(
            False,
            "far-from-start",
            f"the first pose is {dist:.2f} m and {math.degrees(turn):.1f} deg from the plan's "
            f"start (at most {config.start_radius_m:.2f} m and "
            f"{math.degrees(config.start_heading_tolerance_rad):.1f} deg)",
        )
    return ACCEPTED


def check_step(
    z: ArrayLike,
    predicted: ArrayLike,
    cov: ArrayLike,
    max_step_m: float,
    max_turn_rad: float,
    roadway: Roadway,
    config: GateConfig,
    inn: Innovation | None = None,
) -> MeasurementCheck:
    """Gate a pose against the prediction: corridor, step length, turn, innovation.

    Parameters
    ----------
    z, predicted : array, shape (3,)
        The measured and the predicted pose (x [m], y [m], theta [rad]).
    cov : array, shape (3, 3)
        Covariance of ``z - predicted``: the predicted pose's plus the measurement's.
    max_step_m, max_turn_rad : float
        What the machine can do in one step [m/step], [rad/step].
    inn : Innovation, optional
        The filter's innovation of ``z``; gated when ``config.innovation_gate``.
    """
    zz, p, C = (np.asarray(a, dtype=float) for a in (z, predicted, cov))
    d = None if inn is None else mahalanobis(inn)
    outside = _corridor(zz, roadway, config)
    if outside is not None:
        return MeasurementCheck(False, outside.reason, outside.detail, d, hold=True)
    k = config.noise_sigmas
    jump = float(np.hypot(*(zz[:2] - p[:2])))
    sigma_xy = math.sqrt(max(float(np.linalg.eigvalsh(C[:2, :2])[-1]), 0.0))
    bound = max_step_m + k * sigma_xy
    if jump > bound:
        return MeasurementCheck(
            False,
            "step-length",
            f"the pose is {jump:.2f} m from the predicted one; one step moves at most "
            f"{max_step_m:.2f} m (+ {k:g} sigma = {bound:.2f} m)",
            d,
        )
    turn = abs(float(wrap_angle(zz[2] - p[2])))
    turn_bound = max_turn_rad + k * math.sqrt(max(float(C[2, 2]), 0.0))
    if turn > turn_bound:
        return MeasurementCheck(
            False,
            "turn",
            f"the heading is {math.degrees(turn):.1f} deg from the predicted one; one step turns "
            f"at most {math.degrees(max_turn_rad):.1f} deg (+ {k:g} sigma = "
            f"{math.degrees(turn_bound):.1f} deg)",
            d,
        )
    if d is not None and config.innovation_gate and d * d > config.innovation_threshold:
        return MeasurementCheck(
            False,
            "innovation",
            f"Mahalanobis distance {d:.2f} of the innovation exceeds "
            f"{math.sqrt(config.innovation_threshold):.2f} (chi-square, 3 dof, "
            f"p = {config.innovation_probability:g})",
            d,
        )
    return MeasurementCheck(True, mahalanobis=d)


__all__ = [
    "ACCEPTED",
    "GateConfig",
    "MeasurementCheck",
    "RejectReason",
    "check_first",
    "check_step",
    "chi2_quantile",
    "chi2_sf",
    "corridor_excess_m",
]
