"""When and how a tracker plans again: from the estimated pose, warm-started by the current plan.

A replan (the paper's online scheme) comes when the pose error passes a threshold
(``ReplanPolicy``), the plan is used up, or the machine is relocalised. It plans from the
estimate with the tracking margins (with the full limits when those leave no plan), covering
the steps still to drive, from the current plan's remaining controls (``warm_start``), and with
quality "fast": the machine waits for it (docs/tracking.md).
"""

from __future__ import annotations

from dataclasses import replace

from numpy.typing import ArrayLike

from planner.control.config import TrackerConfig
from planner.control.state import TrackerState
from planner.model.errors import PlanInfeasible
from planner.model.plan import Plan
from planner.model.problem import MAX_FOLLOW_ON_STEPS, PlanRequest
from planner.model.units import FloatArray
from planner.planning.search import PlannerOptions, WarmStart, plan


def follow_on_steps_for(covered: int) -> int:
    """Follow-on steps a tracking plan gets so that it covers ``covered`` steps (at least one
    step, so a plan is never empty)."""
    return min(max(covered - 1, 1), MAX_FOLLOW_ON_STEPS)


def plan_for(
    config: TrackerConfig,
    start: ArrayLike,
    covered: int,
    warm: WarmStart | None = None,
    *,
    online: bool = False,
) -> Plan:
    """Plan from ``start`` with enough follow-on steps to cover ``covered`` steps in all.

    With the tracking margins first; when those leave no feasible plan, with the full limits
    (the controller then has less authority, but a plan within the limits beats none). A
    replan passes the current plan's remaining controls as ``warm`` (docs/tracking.md) and is
    ``online``: it plans with quality "fast" whatever the request asks, since the machine waits
    for it (the exact-area refinement of "best" takes seconds).
    """
    follow_on = follow_on_steps_for(covered)

    def request_of(c: TrackerConfig) -> PlanRequest:
        r = c.planning_request(start, follow_on)
        return replace(r, quality="fast") if online else r

    try:
        return plan(request_of(config), PlannerOptions(), warm)
    except PlanInfeasible:
        if config.step_margin == 1.0 and config.turn_margin == 1.0:
            raise
        return plan(
            request_of(replace(config, step_margin=1.0, turn_margin=1.0)), PlannerOptions(), warm
        )


def warm_start(state: TrackerState) -> WarmStart | None:
    """The current plan's controls from the reference index on: a replan's warm start (None
    when the plan is used up). Read from the stored state only, so a session resumed after a
    restart replans exactly as it would have."""
    idx = min(state.index, len(state.plan_v))
    if idx >= len(state.plan_v):
        return None
    return WarmStart(state.plan_v[idx:], state.plan_omega[idx:])


def with_plan(state: TrackerState, p: Plan, replans: int) -> TrackerState:
    """``state`` tracking ``p`` from its first step (rolled out once, here)."""
    return replace(
        state,
        plan_start=p.request.start.as_tuple(),
        plan_poses=tuple((float(a), float(b), float(c)) for a, b, c in p.poses),
        plan_v=tuple(float(x) for x in p.v),
        plan_omega=tuple(float(x) for x in p.omega),
        transition_steps=p.metrics.transition_steps,
        index=0,
        replans=replans,
    )


def needs_replan(config: TrackerConfig, state: TrackerState, err: FloatArray) -> bool:
    rp = config.replan
    if not rp.enabled or state.replans >= rp.max_replans:
        return False
    return bool(
        abs(err[1]) > rp.lateral_threshold_m
        or abs(err[2]) > rp.heading_threshold_rad
        or abs(err[0]) > rp.along_threshold_m
    )
