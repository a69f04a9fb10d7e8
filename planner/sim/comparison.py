"""Closed-loop comparison of plan variants: the loop a variant is tracked in, and the numbers the
comparison table reports of a plan's wheel speeds and of a variant's runs.

``roadheader compare`` (api/compare.py) plans every variant, then tracks each one here once per
seed, in the paper's noisy closed loop (track slip, UWB noise, the SVD-UKF)::

    request + plan               --simulation_config---->  SimulationConfig
    request + planner + plan     --variant_runs--------->  [SeedRun], one per seed
    SeedRun                      --run_or_error--------->  SimulationResult | "Kind: message"
    request + planner + plan     --simulate_variant----->  [SimulationResult], one per seed
    a plan's wheel speeds [rpm]  --wheel_speed_metrics-->  WheelSpeedMetrics
    [SimulationResult]           --closed_loop_summary-->  ClosedLoopSummary

The errors are the planner's own: ``variant_runs`` and ``simulate_variant`` raise PlanInfeasible or
SolverFailed when the tracker's initial plan fails, ``simulate_variant`` FilterDiverged when the
filter does (``run_or_error`` returns it). The runs of a batch go through a ``RunMap``
(``planner.sim.sweeps``), in this process by default.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from itertools import pairwise

from planner.control.replanning import follow_on_steps_for
from planner.model.errors import PlannerError
from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.planning.search import plan_with
from planner.sim.plant import NoiseModel
from planner.sim.scenarios import PAPER_FILTER
from planner.sim.simulation import (
    NOISY_BAND,
    SeedRun,
    SimulationConfig,
    SimulationResult,
    initial_plan_for,
    run_seed,
    summarise,
    tracker_config,
)
from planner.sim.sweeps import RunMap, serial_map

MIN_SIM_STEPS = 30
"""Shortest closed-loop run of a variant [steps] (the paper's trajectory 1 runs 30)."""
SETTLE_STEPS = 5
"""Steps a run lasts beyond the variant's step limit or transition, whichever is longer: one
residual window (the paper's trajectory 2, 40 steps allowed, runs 45)."""


# --- the closed loop ---------------------------------------------------------------------------


def simulation_config(request: PlanRequest, plan: Plan) -> SimulationConfig:
    """The closed loop a variant is simulated in: the paper's slip and UWB noise, its SVD-UKF.

    Parameters
    ----------
    request : PlanRequest
        The variant's request.
    plan : Plan
        The variant's plan: a transition longer than the step limit lengthens the run.

    The tracker plans again from the request, with its margins on the step and turn limits (and
    the full limits when the margins leave no plan), so an optimal variant's tracked plan may
    differ a little from its compared one.
    """
    n = max(request.limits.max_steps, plan.metrics.transition_steps)
    # The tracker's plans and replans are online ones: quality "fast", whatever the variant's
    # (a "best" plan costs seconds, per seed and per replan); the table shows the variant's plan.
    return SimulationConfig(
        replace(request, quality="fast"),
        filter=PAPER_FILTER,
        noise=NoiseModel(),
        band=NOISY_BAND,
        steps=max(MIN_SIM_STEPS, n + SETTLE_STEPS),
    )


def variant_runs(
    request: PlanRequest, planner: str, plan: Plan, seeds: Sequence[int]
) -> list[SeedRun]:
    """The runs of the variant (``request`` planned by ``planner`` as ``plan``), one per seed.

    An optimal variant runs as ``run_seeds`` runs a scenario: the tracker plans it again with
    its margins on the step and turn limits. A baseline's own plan is tracked (the tracker would
    plan optimally), planned under the same margins and with a follow-on that covers the run; a
    replan during the run, when the machine strays, is an optimal one.

    Raises
    ------
    PlannerError
        PlanInfeasible or SolverFailed of the tracked plan (planned here, once for every seed).
    """
    config = simulation_config(request, plan)
    if planner == "optimal":
        first = initial_plan_for(config)
    else:
        follow_on = follow_on_steps_for(config.steps)  # as the tracker's own plans
        margined = tracker_config(config).planning_request(request.start.as_tuple(), follow_on)
        first = plan_with(margined, planner)
    return [SeedRun(replace(config, seed=s), first) for s in seeds]


def run_or_error(run: SeedRun) -> SimulationResult | str:
    """One run of a variant, or the planner error that ended it as ``"Kind: message"`` (an
    error as a value: one variant's diverged filter leaves the batch's other runs standing)."""
    try:
        return run_seed(run)
    except PlannerError as exc:  # FilterDiverged, or a replan that failed
        return f"{type(exc).__name__}: {exc}"


def simulate_variant(
    request: PlanRequest,
    planner: str,
    plan: Plan,
    seeds: Sequence[int],
    on_result: Callable[[SimulationResult], None] | None = None,
    map_runs: RunMap = serial_map,
) -> list[SimulationResult]:
    """The variant's ``variant_runs`` run through ``map_runs`` (here, in order, by default).

    Raises
    ------
    PlannerError
        PlanInfeasible or SolverFailed of the tracked plan, FilterDiverged of a run.
    """
    return map_runs(run_seed, variant_runs(request, planner, plan, seeds), on_result)


# --- the plan's wheel speeds -------------------------------------------------------------------


@dataclass(frozen=True)
class WheelSpeedMetrics:
    """What a plan's drive-wheel speeds cost the machine."""

    max_change_rpm: float
    """Largest change of either track's wheel speed from one step to the next, over the whole
    plan (mechanical wear) [rpm]."""
    mean_track_difference_rpm: float
    """Mean of |left - right| wheel speed over the transition steps: the skid steering that
    turns the machine, a proxy for track slip and drive power [rpm]."""


def wheel_speed_metrics(
    left_rpm: Sequence[float], right_rpm: Sequence[float], transition_steps: int
) -> WheelSpeedMetrics:
    """The wheel-speed metrics of a plan's per-step speeds (rpm, as ``WheelSpeeds.left_rpm``).

    Parameters
    ----------
    left_rpm, right_rpm : sequence of float, length n
        Each track's wheel speed per step, follow-on included [rpm].
    transition_steps : int
        The first steps that make the transition (the mean difference is over these).

    Examples
    --------
    >>> wheel_speed_metrics([0.25, 0.5, 0.5], [0.0, 0.25, 0.5], 2)
    WheelSpeedMetrics(max_change_rpm=0.25, mean_track_difference_rpm=0.25)
    """
    changes = [abs(b - a) for w in (left_rpm, right_rpm) for a, b in pairwise(w)]
    diffs = [abs(a - b) for a, b in zip(left_rpm[:transition_steps], right_rpm, strict=False)]
    max_change = max(changes, default=0.0)
    mean_diff = sum(diffs) / len(diffs) if diffs else 0.0
    return WheelSpeedMetrics(max_change, mean_diff)


# --- the runs over the seeds -------------------------------------------------------------------


@dataclass(frozen=True)
class ClosedLoopSummary:
    """A variant's closed-loop runs over the seeds (``None``: no value, e.g. no runs)."""

    seeds: int
    """Closed-loop runs (0: not simulated)."""
    converged_runs: int
    converged_step_mean: float | None
    """Mean converged step over the runs that converged (None: none did) [step]."""
    converged_step_worst: int | None
    """Latest converged step over the seeds; None when a run never converged [step]."""
    residual_lateral_mean_m: float | None
    """Mean over the seeds of a run's mean |offset from the centre line| over its last 5 steps."""
    residual_lateral_worst_m: float | None
    derived_area_mean_m2: float | None
    """Mean over the seeds of the derived area of the path really driven, slip and all [m^2]."""


def closed_loop_summary(runs: Sequence[SimulationResult]) -> ClosedLoopSummary:
    """What the comparison table reports of a variant's runs (one per seed)."""
    if not runs:
        return ClosedLoopSummary(0, 0, None, None, None, None, None)
    s = summarise([r.metrics for r in runs])
    conv, lat = s["converged_step"], s["residual_lateral_m"]
    return ClosedLoopSummary(
        seeds=len(runs),
        converged_runs=conv.count,
        converged_step_mean=conv.mean if math.isfinite(conv.mean) else None,
        converged_step_worst=int(conv.worst) if conv.count == len(runs) else None,
        residual_lateral_mean_m=lat.mean,
        residual_lateral_worst_m=lat.worst,
        derived_area_mean_m2=s["derived_area_m2"].mean,
    )
