"""What a planning request asks for: start pose, roadway, vehicle, limits and requirements.

All angles are radians here; ``api/`` converts from the degrees of the wire format.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from planner.model._checks import finite, in_range, positive
from planner.model.errors import InvalidGeometry, InvalidParameter
from planner.model.keep_out import MAX_ZONES, KeepOutZone
from planner.model.roadway import Roadway
from planner.model.vehicle import Slip, Vehicle

MAX_STEPS_CAP = 40
"""Largest step-count limit a request may ask for (one cached solver per step count)."""
MAX_FOLLOW_ON_STEPS = 200
"""Largest number of follow-on steps along the line a request may ask for."""
Quality = Literal["fast", "best"]
QUALITIES: tuple[Quality, ...] = ("fast", "best")


@dataclass(frozen=True)
class Pose:
    """A mine-frame pose of the reference point P."""

    x_m: float
    y_m: float
    heading_rad: float
    """From +X, counter-clockwise [rad]."""

    def __post_init__(self) -> None:
        finite("start.x_m", self.x_m)
        finite("start.y_m", self.y_m)
        finite("start.heading_deg", self.heading_rad)

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.heading_rad)


@dataclass(frozen=True)
class Limits:
    """Control limits of a plan (defaults: the paper's safety limit and engineering choices)."""

    max_step_m: float = 0.8
    """Longest step |v| [m/step] (the paper's safety limit)."""
    min_step_m: float = 0.2
    """Shortest step [m/step]: the machine cannot turn in place in the rock."""
    max_turn_rad_per_step: float = math.radians(3.0)
    """Largest heading change in one step |omega| [rad/step]."""
    max_turn_change_rad_per_step: float = math.radians(1.5)
    """Largest change of omega between consecutive steps [rad/step per step] (smoothness)."""
    max_steps: int = 15
    """Step-count limit N of the transition (the paper's example: 6)."""
    step_duration_s: float = 300.0
    """Duration dt of one step [s] (the paper: usually more than 5 minutes)."""

    def __post_init__(self) -> None:
        positive("limits.max_step_m", self.max_step_m)
        in_range("limits.min_step_m", self.min_step_m, 0.0, self.max_step_m)
        in_range("limits.max_turn_deg_per_step", self.max_turn_rad_per_step, 1e-6, math.pi / 4)
        positive("limits.max_turn_change_deg_per_step", self.max_turn_change_rad_per_step)
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int):
            raise InvalidParameter(
                "limits.max_steps", f"must be an integer, got {self.max_steps!r}"
            )
        if not 1 <= self.max_steps <= MAX_STEPS_CAP:
            raise InvalidParameter(
                "limits.max_steps", f"must be in [1, {MAX_STEPS_CAP}], got {self.max_steps}"
            )
        in_range("limits.step_duration_s", self.step_duration_s, 1e-3, 86400.0)


@dataclass(frozen=True)
class Requirements:
    """The paper's operational requirements, each a switch, plus the terminal tolerances."""

    head_may_cross_centre_line: bool = True
    """Whether the head H may cross the centre line (checked along every arc)."""
    final_along_min_m: float | None = None
    """Lower bound on the along-line coordinate s of P at the end of the transition [m]."""
    final_along_max_m: float | None = None
    """Upper bound on that coordinate [m]."""
    constant_controls: bool = False
    """One (v, omega) for every transition step instead of free per-step controls."""
    terminal_lateral_tol_m: float = 0.01
    """Largest |d| of P at the end of the transition [m]."""
    terminal_heading_tol_rad: float = math.radians(0.2)
    """Largest heading error against the line at the end of the transition [rad]."""

    def __post_init__(self) -> None:
        if self.final_along_min_m is not None:
            finite("requirements.final_along_min_m", self.final_along_min_m)
        if self.final_along_max_m is not None:
            finite("requirements.final_along_max_m", self.final_along_max_m)
        if (
            self.final_along_min_m is not None
            and self.final_along_max_m is not None
            and self.final_along_min_m > self.final_along_max_m
        ):
            raise InvalidParameter(
                "requirements.final_along_max_m",
                f"must be >= final_along_min_m ({self.final_along_min_m}), "
                f"got {self.final_along_max_m}",
            )
        in_range("requirements.terminal_lateral_tol_m", self.terminal_lateral_tol_m, 1e-4, 10.0)
        in_range("requirements.terminal_heading_tol_deg", self.terminal_heading_tol_rad, 1e-5, 0.5)


@dataclass(frozen=True)
class PlanRequest:
    """Everything a plan depends on; all but ``start`` default to docs/model.md."""

    start: Pose
    roadway: Roadway = field(default_factory=Roadway)
    vehicle: Vehicle = field(default_factory=Vehicle)
    limits: Limits = field(default_factory=Limits)
    requirements: Requirements = field(default_factory=Requirements)
    slip: Slip = field(default_factory=Slip)
    """Nominal slip used for the wheel-speed limit and the wheel speeds of the plan."""
    follow_on_steps: int = 5
    """Steps along the centre line after the transition (the paper's displacement section)."""
    quality: Quality = "fast"
    """``"fast"``: the NLP's plan (tens of ms); ``"best"``: that plan refined on the exact
    derived area (planner/planning/refine.py; docs/model.md, "Exact-area refinement"), never
    worse."""
    keep_out: tuple[KeepOutZone, ...] = ()
    """Zones the swept region must not intersect (a hard requirement); none by default."""

    def __post_init__(self) -> None:
        if not isinstance(self.keep_out, tuple | list) or len(self.keep_out) > MAX_ZONES:
            raise InvalidParameter("keep_out", f"must be a list of at most {MAX_ZONES} zones")
        object.__setattr__(self, "keep_out", tuple(self.keep_out))
        for i, zone in enumerate(self.keep_out):
            if not isinstance(zone, KeepOutZone):
                raise InvalidParameter(f"keep_out[{i}]", "must be a KeepOutZone")
        if self.quality not in QUALITIES:
            raise InvalidParameter("quality", f"must be one of {QUALITIES}, got {self.quality!r}")
        if isinstance(self.follow_on_steps, bool) or not isinstance(self.follow_on_steps, int):
            raise InvalidParameter(
                "follow_on_steps", f"must be an integer, got {self.follow_on_steps!r}"
            )
        if not 0 <= self.follow_on_steps <= MAX_FOLLOW_ON_STEPS:
            raise InvalidParameter(
                "follow_on_steps",
                f"must be in [0, {MAX_FOLLOW_ON_STEPS}], got {self.follow_on_steps}",
            )
        if self.roadway.width_m <= self.vehicle.width_m:
            raise InvalidGeometry(
                "roadway.width_m",
                f"corridor {self.roadway.width_m} m is not wider than the machine "
                f"({self.vehicle.width_m} m)",
            )
        scene = max(self.vehicle.length_m, self.roadway.width_m)
        offset = abs(float(self.roadway.to_road(self.start.as_tuple()[:2])[1]))
        if offset > 10.0 * scene:
            raise InvalidGeometry(
                "start",
                f"start is {offset:.1f} m from the centre line; a path correction plans "
                f"offsets up to {10.0 * scene:.0f} m",
            )
