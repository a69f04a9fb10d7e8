"""Warm replans: a previous plan's controls, corrected onto the new start without a solve.

A replan starts part-way along a previous plan, a little off its path (the tracker replans when
the estimate drifts). The steps still to drive (``WarmStart``: the rest of its transition, then
its follow-on steps, truncated or padded to the step count the cold search solves first) miss
the terminal tolerances by about the start's offset, and they are an optimum of a neighbouring
problem. ``corrected`` moves them, by the least change in scaled controls, until the end pose
lies on the line (a Gauss-Newton step on the end offset, whose gradient is the arc rollout's,
``refine.ControlProblem.end_offset``; the end heading is linear in the turns), while every linear
limit the previous plan touches is held where it is (an active set, as refine.py keeps one).
The search (planner/planning/search.py) takes the result only when it verifies and cuts
nothing; otherwise a warm NLP solve follows, then the cold search (docs/model.md, "Warm
replans").

Straight roadways only (the end offset's gradient is the straight line's); on a roadway with
bends or with keep-out zones near the plan the warm NLP solve runs directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.model.errors import InvalidParameter
from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.model.units import FloatArray
from planner.planning.refine import ControlProblem

CORRECTION_STEPS = 4
"""Gauss-Newton steps of ``corrected`` (each one linear solve of 2n unknowns)."""
ACTIVE_SETS = 4
"""Times a step may add the linear limits it would break to the held set and start again."""
TARGET_SHARE = 0.5
"""The corrected end pose lies within this share of the terminal tolerances (a margin for the
re-simulated check, which allows 1e-6 beyond them)."""
ACTIVE_TOL = 1e-7
"""A linear limit within this [m/step or rad/step, as its row] of its bound is held."""
CUTS_NOTHING_M2 = 1e-7
"""A corrected plan is the answer only when its exact derived area is below this [m^2]: it
cuts nothing, so no cold plan of the same step count has less area by more than this (a
corrected plan that cuts a sliver may be beaten by the NLP, which then runs)."""


@dataclass(frozen=True)
class WarmStart:
    """A previous plan's controls from where the machine is now: the warm start of a replan.

    The replan starts part-way along the previous plan; the steps still to drive (the rest of
    its transition, then its follow-on steps) are the initial guess of the new solve, truncated
    or padded to its step count (docs/model.md, "Warm replans"). Mine frame, like ``Plan.v``.
    """

    v: tuple[float, ...]
    """Step lengths still to drive [m/step]."""
    omega: tuple[float, ...]
    """Turns still to drive [rad/step]."""

    def __post_init__(self) -> None:
        if len(self.v) != len(self.omega):
            raise InvalidParameter("warm_start", "v and omega must have the same length")
        if not all(math.isfinite(x) for x in (*self.v, *self.omega)):
            raise InvalidParameter("warm_start", "the controls must be finite")

    @classmethod
    def from_plan(cls, previous: Plan, steps_done: int = 0) -> WarmStart:
        """The warm start of a replan after ``steps_done`` steps of ``previous``."""
        return cls(
            tuple(float(x) for x in previous.v[steps_done:]),
            tuple(float(x) for x in previous.omega[steps_done:]),
        )


def corrected(
    request: PlanRequest, v: FloatArray, omega: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """Transition controls near ``(v, omega)`` (mine frame, shape (n,)) whose end pose meets
    the terminal tolerances, every linear limit they touch held; None when none was found
    within ``CORRECTION_STEPS`` (or the roadway bends). Not verified: the caller re-simulates
    and checks them (``planning.violations``)."""
    if request.roadway.has_bends or v.size == 0:
        return None
    n = v.size
    prob = ControlProblem(request, n)
    req = request.requirements
    lat_tol = TARGET_SHARE * req.terminal_lateral_tol_m
    head_tol = TARGET_SHARE * req.terminal_heading_tol_rad
    x = np.concatenate([v, omega]).astype(float)
    scale = prob.scale
    heading = np.concatenate([np.zeros(n), np.ones(n)])  # the end heading is th0 + sum(omega)
    targeted = np.all(np.abs(prob.a_lin) == heading, axis=1)  # its tolerance rows: the goal's
    # the limits the previous plan touches
    held = (prob.a_lin @ x - prob.b_lin >= -ACTIVE_TOL) & ~targeted
    for _ in range(CORRECTION_STEPS):
        d, grad = prob.end_offset(x)
        th = prob.th0 + float(np.sum(x[n:]))
        goal = np.array([np.clip(d, -lat_tol, lat_tol) - d, np.clip(th, -head_tol, head_tol) - th])
        if not goal.any():
            return x[:n], x[n:]
        for _ in range(ACTIVE_SETS):
            # least change in scaled controls z = x / scale: [J; A_held] dz = [goal; 0]
            rows = np.vstack([grad, heading, prob.a_lin[held]]) * scale[None, :]
            rhs = np.concatenate([goal, np.zeros(int(held.sum()))])
            dz, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
            if not np.allclose(rows[:2] @ dz, goal, rtol=0.0, atol=1e-12):
                return None  # the held limits leave no room to reach the line
            trial = x + dz * scale
            # a held row keeps its value (IPOPT may leave one ~1e-8 past its bound, which the
            # check allows); any other row must stay within its bound
            broken = (prob.a_lin @ trial - prob.b_lin > 0.0) & ~held
            if not broken.any():
                break
            held |= broken
        else:
            return None
        x = trial
    d, _ = prob.end_offset(x)
    th = prob.th0 + float(np.sum(x[n:]))
    if abs(d) > req.terminal_lateral_tol_m or abs(th) > req.terminal_heading_tol_rad:
        return None
    return x[:n], x[n:]
