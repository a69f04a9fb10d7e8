"""What a tracker is told: the filter and its noise, when to replan, the step policy, margins.

``TrackerConfig`` holds everything a tracker needs besides the plan (planner/control/tracking.py
runs it); each part is a frozen dataclass checked in ``__post_init__``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from planner.control.law import ControllerGains
from planner.estimation import model as em
from planner.estimation.gating import GateConfig
from planner.model._checks import in_range
from planner.model.errors import InvalidParameter
from planner.model.problem import PlanRequest, Pose
from planner.model.units import wrap_angle
from planner.model.vehicle import Slip

FilterKind = Literal["svd-ukf", "none"]


@dataclass(frozen=True)
class FilterConfig:
    """The state estimator and the noise it assumes."""

    kind: FilterKind = "svd-ukf"
    """"svd-ukf": the SVD unscented Kalman filter with slip states; "none": raw measurements."""
    position_sigma_m: float = em.UWB_POSITION_SIGMA_M
    heading_sigma_rad: float = em.UWB_HEADING_SIGMA_RAD
    slip_low: float = em.SLIP_LOW
    slip_high: float = em.SLIP_HIGH
    slip_walk_std: float = em.SLIP_WALK_STD
    """Drift of the estimated mean slip per step [1/step]."""
    slip_per_step_random: bool = True
    """Whether the slip is redrawn every step (the paper) or only a fixed bias to estimate."""
    slip_prior_sigma: float | None = None
    """1-sigma uncertainty of the initial mean-slip estimate [1]; None: that of a slip drawn
    from U[slip_low, slip_high] (an unknown bias). When the slip is known to be drawn afresh
    every step around the nominal mean (the paper's Table 2), a small value keeps the estimate
    from chasing that white noise."""

    def __post_init__(self) -> None:
        if self.kind not in ("svd-ukf", "none"):
            raise InvalidParameter("filter.kind", f"must be 'svd-ukf' or 'none', got {self.kind!r}")
        in_range("filter.position_sigma_m", self.position_sigma_m, 1e-6, 10.0)
        in_range("filter.heading_sigma_deg", self.heading_sigma_rad, 1e-6, 1.0)
        in_range("filter.slip_low", self.slip_low, 0.0, 0.95)
        in_range("filter.slip_high", self.slip_high, self.slip_low, 0.95)
        in_range("filter.slip_walk_std", self.slip_walk_std, 0.0, 0.5)
        if self.slip_prior_sigma is not None:
            in_range("filter.slip_prior_sigma", self.slip_prior_sigma, 1e-6, 0.5)


@dataclass(frozen=True)
class ReplanPolicy:
    """When to plan again from the estimated pose."""

    enabled: bool = True
    lateral_threshold_m: float = 0.5
    """Replan when the lateral error against the reference exceeds this [m]."""
    heading_threshold_rad: float = math.radians(10.0)
    """... or the heading error exceeds this [rad]."""
    along_threshold_m: float = 1.5
    """... or the along-track lag or lead exceeds this [m]."""
    max_replans: int = 5

    def __post_init__(self) -> None:
        in_range("replan.lateral_threshold_m", self.lateral_threshold_m, 1e-3, 100.0)
        in_range("replan.heading_threshold_deg", self.heading_threshold_rad, 1e-4, math.pi)
        in_range("replan.along_threshold_m", self.along_threshold_m, 1e-3, 1000.0)
        if not 0 <= self.max_replans <= 100:
            raise InvalidParameter("replan.max_replans", "must be in [0, 100]")


@dataclass(frozen=True)
class StepPolicy:
    """Adaptive step length: shorter steps when the estimate is uncertain or off the line."""

    adaptive: bool = False
    target_lateral_m: float = 0.03
    """Lateral accuracy the adaptive policy aims for [m]."""
    min_step_m: float = 0.4
    """Shortest step the adaptive policy commands [m/step]."""

    def __post_init__(self) -> None:
        in_range("step_policy.target_lateral_m", self.target_lateral_m, 1e-3, 1.0)
        in_range("step_policy.min_step_m", self.min_step_m, 0.0, 10.0)


@dataclass(frozen=True)
class TrackerConfig:
    """Everything a tracker needs besides the plan."""

    request: PlanRequest
    """The plan request; replans use it with the start replaced."""
    gains: ControllerGains = field(default_factory=ControllerGains)
    filter: FilterConfig = field(default_factory=FilterConfig)
    replan: ReplanPolicy = field(default_factory=ReplanPolicy)
    step_policy: StepPolicy = field(default_factory=StepPolicy)
    known_slip: Slip | None = None
    """Slip to convert commands with when not estimating (default: the request's nominal slip)."""
    gate: GateConfig = field(default_factory=GateConfig)
    """How measurements are checked before they are fused, and when the session holds."""
    horizon_steps: int = 30
    """Steps the plan must cover (follow-on steps are added to reach it)."""
    step_margin: float = 0.9
    """Plans for tracking use this fraction of the step-length limit, so that the controller
    keeps authority to make up a lag (commands still use the full limit)."""
    turn_margin: float = 0.8
    """... and this fraction of the turn limit, to remove heading errors while the plan turns."""

    def __post_init__(self) -> None:
        in_range("horizon_steps", self.horizon_steps, 1, 10000)
        in_range("step_margin", self.step_margin, 0.1, 1.0)
        in_range("turn_margin", self.turn_margin, 0.1, 1.0)

    def planning_request(self, start: ArrayLike, follow_on_steps: int) -> PlanRequest:
        """The request a tracker plans with: margins applied, ``start`` (x, y, theta)."""
        s = np.asarray(start, dtype=float)
        lim = self.request.limits
        limits = replace(
            lim,
            max_step_m=lim.max_step_m * self.step_margin,
            min_step_m=min(lim.min_step_m, lim.max_step_m * self.step_margin),
            max_turn_rad_per_step=lim.max_turn_rad_per_step * self.turn_margin,
        )
        return replace(
            self.request,
            start=Pose(float(s[0]), float(s[1]), float(wrap_angle(s[2]))),
            limits=limits,
            follow_on_steps=follow_on_steps,
        )
