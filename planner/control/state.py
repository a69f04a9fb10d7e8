"""What a tracker remembers and answers: its storable state, one step's output, its faults.

``TrackerState`` is the whole state between two measurements (the plan's controls, the filter
belief, the reference index), plain enough to store after every measurement and resume exactly;
``TrackerOutput`` is what one measurement produces, ``Fault`` what went wrong on the way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from planner.control.law import Command
from planner.estimation.gating import ACCEPTED, MeasurementCheck
from planner.model.plan import Plan
from planner.model.units import FloatArray
from planner.model.vehicle import Slip

Status = Literal["executing", "holding", "succeeded", "aborted"]
""""aborted" is no longer produced (a used-up plan without a new one holds); sessions stored
with it stay readable."""
OPEN_STATUSES = frozenset({"executing", "holding"})
FaultKind = Literal["measurement-rejected", "replan-failed", "covariance-repaired", "holding"]


@dataclass(frozen=True)
class TrackerState:
    """The complete, storable state of a tracker between two measurements."""

    plan_start: tuple[float, float, float]
    """Start pose of the current plan (mine frame)."""
    plan_v: tuple[float, ...]
    plan_omega: tuple[float, ...]
    plan_poses: tuple[tuple[float, float, float], ...]
    """Reference poses of the plan, start included (rolled out once, when the plan is set)."""
    transition_steps: int
    index: int
    """Steps commanded on the current plan so far (the reference index)."""
    belief_x: tuple[float, ...] | None
    belief_cov: tuple[tuple[float, ...], ...] | None
    repairs: int
    last_wheels: tuple[float, float] | None
    """Wheel speeds [rad/step] commanded last step (for the filter's prediction)."""
    replans: int
    status: Status
    sequence: int
    """Measurements and relocalisations taken so far (the session's sequence counter)."""
    symmetrisations: int = 0
    """Covariance symmetrisations beyond round-off so far (``UKFState.symmetrisations``)."""
    consecutive_rejections: int = 0
    """Poses rejected in a row up to now."""
    steps_held: int = 0
    """Measurements answered without driving (holding, or no estimate yet); they do not count
    toward the horizon."""
    raw_pose: tuple[float, float, float] | None = None
    """With ``filter="none"``: the last estimate (x, y, theta), for the physical gate."""
    raw_pose_cov: tuple[tuple[float, ...], ...] | None = None
    """With ``filter="none"``: its covariance (3, 3)."""
    hold_reason: str | None = None
    """Why the session holds (None unless holding)."""

    @property
    def steps_driven(self) -> int:
        """Measurements answered with a command to drive."""
        return self.sequence - self.steps_held

    @property
    def reference_poses(self) -> FloatArray:
        """Shape (n+1, 3): the plan's poses, start included."""
        return np.array(self.plan_poses)


@dataclass(frozen=True)
class TrackerOutput:
    """What one measurement produces."""

    sequence: int
    estimate: FloatArray
    """Estimated pose (x, y, theta)."""
    slip: Slip
    """Slip used to convert the command (estimated, or the known/nominal one)."""
    error: FloatArray
    """Estimated pose against the reference, in the reference frame: (along, lateral, heading)."""
    command: Command
    reference_index: int
    reference: FloatArray
    """The reference pose the command tracked (x, y, theta)."""
    replanned: bool
    status: Status
    plan: Plan | None
    """The new plan when replanned."""
    measurement: MeasurementCheck = ACCEPTED
    """Whether the pose was fused, and why not."""
    faults: tuple[Fault, ...] = ()
    """What went wrong in this step (rejections, replan failures, covariance repairs, holding)."""


@dataclass(frozen=True)
class Fault:
    """Something of one step the operator should know about."""

    kind: FaultKind
    """"measurement-rejected", "replan-failed", "covariance-repaired" or "holding"."""
    detail: str
    """What happened, with its numbers."""
