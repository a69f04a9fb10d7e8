"""The plan: what every planner (optimal or baseline) returns, scored by the exact metric."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, TypeAlias

import numpy as np
import shapely

from planner.model.problem import PlanRequest, Pose
from planner.model.units import FloatArray
from planner.model.vehicle import WheelSpeeds

Section = Literal["transition", "follow_on"]
Region: TypeAlias = shapely.Polygon | shapely.MultiPolygon


class SweptRegion:
    """A plan's exact swept region (mine frame), computed on its first read.

    A plan proven to cut nothing (every body corner in the corridor: its derived and overcut
    areas are zero exactly) needs no overlay to be chosen, so its region, the costliest part
    of its score, waits until a plot, an answer or a keep-out check reads it; a tracker acting
    on a replan's controls never pays for it (docs/model.md, "Warm replans"). Pickling
    computes it: a plan leaves its process whole.
    """

    __slots__ = ("_compute", "_region")

    def __init__(self, region: Region | None = None, compute: Callable[[], Region] | None = None):
        if (region is None) == (compute is None):
            raise ValueError("give the region or the function that computes it")
        self._region = region
        self._compute = compute

    @property
    def region(self) -> Region:
        if self._region is None:
            assert self._compute is not None
            self._region = self._compute()
            self._compute = None
        return self._region

    @property
    def computed(self) -> bool:
        """Whether the region has been computed (for tests and benchmarks)."""
        return self._region is not None

    def __getstate__(self) -> Region:
        return self.region

    def __setstate__(self, region: Region) -> None:
        self._region = region
        self._compute = None


@dataclass(frozen=True)
class PlanStep:
    """One step of a plan: the controls held over it and where it ends."""

    index: int
    """1-based step number."""
    section: Section
    v_m_per_step: float
    turn_rad_per_step: float
    pose: Pose
    """Pose of P after the step (mine frame)."""
    head: tuple[float, float]
    """Head point H after the step (mine frame) [m]."""
    rear: tuple[float, float]
    """Rear point R after the step (mine frame) [m]."""
    wheel_speeds: WheelSpeeds
    """Wheel speeds that drive the step under the request's nominal slip."""


@dataclass(frozen=True)
class AreaMetrics:
    """Exact (shapely) excavation areas of a path."""

    swept_area_m2: float
    derived_area_m2: float
    """Swept region minus the designed corridor minus the start footprint."""
    overcut_left_m2: float
    overcut_right_m2: float


@dataclass(frozen=True)
class PlanMetrics:
    """The scores of a plan; areas are of the transition and follow-on together."""

    transition_steps: int
    swept: SweptRegion = field(repr=False, compare=False)
    """The region ``swept_area_m2`` measures (a function of the request and the steps, so
    left out of comparisons)."""
    derived_area_m2: float
    overcut_left_m2: float
    overcut_right_m2: float
    max_step_m: float
    final_lateral_error_m: float
    """|d| of P at the end of the transition [m]."""
    final_heading_error_rad: float
    """|heading - line heading| at the end of the transition [rad]."""
    head_crossed_centre_line: bool
    keep_out_clearance_m: float | None = None
    """Least distance of the swept region to any keep-out zone [m] (0 if it touches one);
    None when the request has no zones."""

    @property
    def swept_area_m2(self) -> float:
        """Ground the footprint covers over the plan [m^2]."""
        return float(shapely.area(self.swept.region))


@dataclass(frozen=True)
class Candidate:
    """One NLP solve considered by the planner."""

    steps: int
    guess: str
    status: str
    feasible: bool
    derived_area_m2: float | None
    iterations: int
    solve_time_ms: float


@dataclass(frozen=True)
class SolverInfo:
    """How the plan was found."""

    status: str
    iterations: int
    solve_time_ms: float
    candidates: tuple[Candidate, ...]
    refine_scores: int = 0
    """Exact scores the exact-area refinement evaluated (0: not run, ``quality="fast"``)."""
    refine_time_ms: float = 0.0
    """Wall time of the refinement, part of ``solve_time_ms`` (report only) [ms]."""
    refined: bool = False
    """Whether the refinement found a strictly better verified plan (and it is this one)."""


@dataclass(frozen=True)
class Plan:
    """A path-correction plan in the mine frame."""

    request: PlanRequest
    planner: str
    """"optimal" or a baseline's name."""
    steps: tuple[PlanStep, ...]
    metrics: PlanMetrics
    solver: SolverInfo

    @property
    def swept_region(self) -> Region:
        """Region swept by the footprint over the whole plan (mine frame)."""
        return self.metrics.swept.region

    @property
    def v(self) -> FloatArray:
        """Step lengths [m/step], shape (n,)."""
        return np.array([s.v_m_per_step for s in self.steps])

    @property
    def omega(self) -> FloatArray:
        """Turns [rad/step], shape (n,)."""
        return np.array([s.turn_rad_per_step for s in self.steps])

    @property
    def poses(self) -> FloatArray:
        """Poses of P, start included, shape (n+1, 3) (mine frame, heading in rad)."""
        rows = [self.request.start.as_tuple()] + [s.pose.as_tuple() for s in self.steps]
        return np.array(rows)
