"""The comparison's closed loop and the table's numbers (planner/sim/comparison.py).

Wheel-speed metrics against hand-derived values and their invariants; the run length against
the rule of docs/comparing-trajectories.md; what a baseline and an optimal variant are tracked
with; the closed-loop summary of hand-made runs.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from planner.model.plan import Plan
from planner.model.problem import Limits
from planner.planning.search import plan_with
from planner.sim.comparison import (
    ClosedLoopSummary,
    WheelSpeedMetrics,
    closed_loop_summary,
    simulate_variant,
    simulation_config,
    wheel_speed_metrics,
)
from planner.sim.simulation import SimulationConfig, SimulationMetrics, SimulationResult
from tests.common import request

# --- wheel speeds ------------------------------------------------------------------------------


def test_wheel_speed_metrics_by_hand() -> None:
    # changes: left 2, 1, 0; right 0, 3, 2 -> 3. |left - right| over 3 steps: 0, 2, 2 -> 4/3
    m = wheel_speed_metrics([1.0, 3.0, 2.0, 2.0], [1.0, 1.0, 4.0, 2.0], 3)
    assert m.max_change_rpm == 3.0
    assert m.mean_track_difference_rpm == pytest.approx(4.0 / 3.0, rel=1e-15)


@pytest.mark.parametrize(
    ("left", "right", "n", "expected"),
    [
        ([], [], 0, WheelSpeedMetrics(0.0, 0.0)),  # no steps
        ([0.5], [0.25], 1, WheelSpeedMetrics(0.0, 0.25)),  # one step: nothing changes
        ([1.0, 2.0], [0.0, 0.0], 0, WheelSpeedMetrics(1.0, 0.0)),  # no transition
        ([1.0, 2.0], [0.0, 0.0], 5, WheelSpeedMetrics(1.0, 1.5)),  # n beyond the plan: all steps
    ],
)
def test_wheel_speed_metrics_edge_cases(
    left: list[float], right: list[float], n: int, expected: WheelSpeedMetrics
) -> None:
    assert wheel_speed_metrics(left, right, n) == expected


speeds = st.lists(st.floats(-50.0, 50.0), min_size=1, max_size=30)


@given(speeds, st.data(), st.floats(-10.0, 10.0), st.floats(0.1, 10.0))
def test_wheel_speed_metrics_invariants(
    left: list[float], data: st.DataObject, shift: float, scale: float
) -> None:
    right = data.draw(st.lists(st.floats(-50.0, 50.0), min_size=len(left), max_size=len(left)))
    n = data.draw(st.integers(0, len(left)))
    m = wheel_speed_metrics(left, right, n)
    assert m.max_change_rpm >= 0.0 and m.mean_track_difference_rpm >= 0.0
    # the tracks are interchangeable
    assert wheel_speed_metrics(right, left, n) == m
    # the same speed added to both tracks changes neither a change nor a difference
    shifted = wheel_speed_metrics([x + shift for x in left], [x + shift for x in right], n)
    assert shifted.max_change_rpm == pytest.approx(m.max_change_rpm, abs=1e-9)
    assert shifted.mean_track_difference_rpm == pytest.approx(m.mean_track_difference_rpm, abs=1e-9)
    # both scale with the speeds
    scaled = wheel_speed_metrics([x * scale for x in left], [x * scale for x in right], n)
    assert scaled.max_change_rpm == pytest.approx(scale * m.max_change_rpm, rel=1e-9, abs=1e-12)
    assert scaled.mean_track_difference_rpm == pytest.approx(
        scale * m.mean_track_difference_rpm, rel=1e-9, abs=1e-12
    )
    # a difference never exceeds the largest speed gap
    gap = max(abs(a - b) for a, b in zip(left, right, strict=True))
    assert m.mean_track_difference_rpm <= gap + 1e-12


# --- the closed loop ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def arc_plan() -> Plan:
    """The arc heuristic's plan of the worked example (no solver: milliseconds)."""
    return plan_with(request(), "arc")


def _with_transition(plan: Plan, steps: int) -> Plan:
    return replace(plan, metrics=replace(plan.metrics, transition_steps=steps))


@pytest.mark.parametrize(
    ("max_steps", "transition", "run_steps"),
    [
        (20, 20, 30),  # the paper's trajectory 1: the shortest run, 30 steps
        (40, 20, 45),  # trajectory 2: 40 allowed, plus one residual window of 5
        (20, 37, 42),  # a transition longer than the limit (a baseline): it plus 5
        (15, 21, 30),  # 21 + 5 = 26, still the shortest run
    ],
)
def test_a_run_lasts_the_limit_or_transition_plus_five_and_at_least_30(
    arc_plan: Plan, max_steps: int, transition: int, run_steps: int
) -> None:
    req = request(limits=Limits(max_steps=max_steps))
    config = simulation_config(req, _with_transition(arc_plan, transition))
    assert config.steps == run_steps


def test_the_tracker_plans_fast_whatever_the_variant_asks(arc_plan: Plan) -> None:
    req = replace(request(), quality="best")
    config = simulation_config(req, arc_plan)
    assert config.request.quality == "fast"
    assert replace(config.request, quality="best") == req  # nothing else of the request changes


def test_the_loop_is_the_papers_noisy_one(arc_plan: Plan) -> None:
    # as the report states it: slip drawn every step from U[0.1, 0.35], UWB noise 0.03 m and
    # 1.5 deg, the SVD-UKF; converged within 0.15 m and 4 deg
    config = simulation_config(request(), arc_plan)
    noise = config.noise
    assert (noise.slip_mode, noise.slip_low, noise.slip_high) == ("random", 0.1, 0.35)
    assert noise.measurement_noise and noise.position_sigma_m == 0.03
    assert math.degrees(noise.heading_sigma_rad) == pytest.approx(1.5, rel=1e-12)
    assert config.filter.kind == "svd-ukf"
    assert config.band.lateral_m == 0.15
    assert math.degrees(config.band.heading_rad) == pytest.approx(4.0, rel=1e-12)


def test_a_baseline_tracks_its_own_plan_under_the_trackers_margins(arc_plan: Plan) -> None:
    req = request()
    lim = req.limits
    seen: list[int] = []
    [run] = simulate_variant(req, "arc", arc_plan, [3], lambda r: seen.append(r.config.seed))
    assert seen == [3] and run.config.seed == 3
    tracked = run.plan
    assert tracked.planner == "arc"
    # the compared plan uses the full limits; the tracked one 90 % of the step, 80 % of the turn
    assert max(s.v_m_per_step for s in arc_plan.steps) > 0.9 * lim.max_step_m
    assert max(s.v_m_per_step for s in tracked.steps) <= 0.9 * lim.max_step_m + 1e-9
    turns = [abs(s.turn_rad_per_step) for s in tracked.steps]
    assert max(turns) <= 0.8 * lim.max_turn_rad_per_step + 1e-12
    # its follow-on covers the whole run (30 steps: the transition of 21 plus 5 is shorter)
    assert len(run.steps) == 30 and len(tracked.steps) >= 30


def test_an_optimal_variant_is_planned_again_by_the_tracker_once_for_every_seed() -> None:
    req = request()
    plan = plan_with(req)
    runs = simulate_variant(req, "optimal", plan, [4, 1])
    assert [r.config.seed for r in runs] == [4, 1]
    assert all(r.plan.planner == "optimal" for r in runs)
    assert runs[0].plan is runs[1].plan  # one initial plan, shared by the seeds
    assert runs[0].plan.request.quality == "fast"


# --- the runs over the seeds -------------------------------------------------------------------


@pytest.fixture(scope="module")
def template(arc_plan: Plan) -> SimulationResult:
    """A run to give hand-made metrics (the summary reads the metrics alone)."""
    metrics = SimulationMetrics(
        converged_step=None,
        residual_lateral_m=0.0,
        residual_along_m=0.0,
        residual_heading_deg=0.0,
        mean_step_m=0.8,
        rms_lateral_m=0.0,
        wheel_speed_total_variation_rpm=0.0,
        wheel_speed_max_change_rpm=0.0,
        replans=0,
        derived_area_m2=0.0,
        filter_repairs=0,
        slip_error=0.0,
    )
    return SimulationResult(SimulationConfig(arc_plan.request), arc_plan, (), metrics)


def _runs(
    template: SimulationResult, rows: list[tuple[int | None, float, float]]
) -> list[SimulationResult]:
    """Runs of (converged step, residual lateral [m], derived area driven [m^2])."""
    out = []
    for conv, lateral, area in rows:
        metrics = replace(
            template.metrics, converged_step=conv, residual_lateral_m=lateral, derived_area_m2=area
        )
        out.append(replace(template, metrics=metrics))
    return out


def test_the_summary_of_no_runs_is_empty() -> None:
    assert closed_loop_summary([]) == ClosedLoopSummary(0, 0, None, None, None, None, None)


def test_the_summary_by_hand(template: SimulationResult) -> None:
    runs = _runs(template, [(10, 0.1, 1.0), (14, 0.4, 2.0), (12, 0.1, 4.5)])
    s = closed_loop_summary(runs)
    assert (s.seeds, s.converged_runs, s.converged_step_worst) == (3, 3, 14)
    assert s.converged_step_mean == pytest.approx(12.0, rel=1e-15)
    assert s.residual_lateral_mean_m == pytest.approx(0.2, rel=1e-12)
    assert s.residual_lateral_worst_m == 0.4
    assert s.derived_area_mean_m2 == pytest.approx(2.5, rel=1e-15)


def test_a_run_that_never_converged_has_no_worst_converged_step(template: SimulationResult) -> None:
    s = closed_loop_summary(_runs(template, [(10, 0.1, 1.0), (None, 0.3, 1.0), (20, 0.2, 1.0)]))
    assert (s.seeds, s.converged_runs) == (3, 2)
    assert s.converged_step_mean == pytest.approx(15.0, rel=1e-15)  # over the converged runs
    assert s.converged_step_worst is None  # "never" in the table
    assert s.residual_lateral_worst_m == 0.3


def test_no_converged_run_has_no_mean_converged_step(template: SimulationResult) -> None:
    s = closed_loop_summary(_runs(template, [(None, 0.5, 1.0), (None, 0.7, 3.0)]))
    assert (s.seeds, s.converged_runs) == (2, 0)
    assert s.converged_step_mean is None and s.converged_step_worst is None
    assert s.residual_lateral_mean_m is not None and math.isclose(s.residual_lateral_mean_m, 0.6)
    assert s.derived_area_mean_m2 == pytest.approx(2.0, rel=1e-15)
