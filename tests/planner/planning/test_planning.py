"""The optimal planner against an independent re-simulation of every plan it returns.

The oracle (``resimulate``, ``check_plan``) lives in tests/oracle.py and shares no code with
``planner/``; its closed-form arc is checked against ``scipy.integrate.solve_ivp`` below.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from planner.model.errors import PlanInfeasible, Relaxation
from planner.model.plan import Plan
from planner.model.problem import MAX_STEPS_CAP, Limits, Requirements
from planner.model.roadway import Roadway
from planner.planning.baselines import BASELINES
from planner.planning.search import plan
from tests.common import (
    OFF_LINE_STARTS,
    ON_LINE_STARTS,
    request,
    request_in_road_frame,
    request_with_slip,
    request_with_vehicle,
)
from tests.oracle import (
    TERMINAL_TOL,
    check_plan,
    exact_arc,
    heading_error,
    relaxed,
    road_coords,
    wheel_rpm,
)


def test_oracle_arc_matches_numerical_integration() -> None:
    """The closed-form arc of the oracle against solve_ivp on the unicycle ODE."""
    rng = np.random.default_rng(7)
    cases = [(0.8, 0.0), (0.8, 1e-7), (0.5, -2e-6), (0.2, math.radians(3.0))]
    cases += [(rng.uniform(0.2, 0.8), rng.uniform(-0.06, 0.06)) for _ in range(6)]
    for v, w in cases:
        x0, y0, th0 = rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-4, 4)
        sol = solve_ivp(
            lambda _t, q, v=v, w=w: [v * math.cos(q[2]), v * math.sin(q[2]), w],
            (0.0, 1.0),
            [x0, y0, th0],
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        x1, y1, th1 = exact_arc(x0, y0, th0, v, w)
        np.testing.assert_allclose([x1, y1, th1], sol.y[:, -1], rtol=0.0, atol=1e-9)


def _broken(kind: str) -> Plan:
    """A valid plan (the arc baseline from the worked example) with one thing broken."""
    p = BASELINES["arc"](request())
    req, lim, rq = p.request, p.request.limits, p.request.requirements
    if kind == "pose":
        steps = list(p.steps)
        q = steps[3].pose
        steps[3] = replace(steps[3], pose=replace(q, x_m=q.x_m + 1e-4))
        return replace(p, steps=tuple(steps))
    if kind == "metrics":
        return replace(p, metrics=replace(p.metrics, final_lateral_error_m=0.0))
    changes = {
        "step": {"limits": replace(lim, max_step_m=0.7)},
        "turn_change": {"limits": replace(lim, max_turn_change_rad_per_step=math.radians(0.5))},
        "wheel": {"vehicle": replace(req.vehicle, max_wheel_speed_rpm=0.1)},
        "head": {"requirements": replace(rq, head_may_cross_centre_line=False)},
        "terminal": {"requirements": replace(rq, terminal_lateral_tol_m=1e-4)},
        "along": {"requirements": replace(rq, final_along_max_m=1.0)},
    }[kind]
    return replace(p, request=replace(req, **changes))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kind", ["pose", "metrics", "step", "turn_change", "wheel", "head", "terminal", "along"]
)
def test_oracle_rejects_a_broken_plan(kind: str) -> None:
    check_plan(BASELINES["arc"](request()), step_cap=60, requirements=False)  # the valid one
    with pytest.raises(AssertionError):
        check_plan(_broken(kind), step_cap=60)


# --- the worked example ----------------------------------------------------------------------


def test_worked_example_plans_within_the_step_limit_with_unavoidable_overcut() -> None:
    p = plan(request())
    resim = check_plan(p)
    assert p.planner == "optimal"
    assert 1 <= p.metrics.transition_steps <= 15
    assert resim.n_transition == p.metrics.transition_steps
    # P starts 1.2 m left of the line, heading 5 deg further left. Its front-left corner is at
    # d = 1.2 + a sin 5 + (W/2) cos 5 = 1.2 + 5 * 0.0872 + 1.4 * 0.9962 = 3.03 m > 2.5 m, so
    # 0.53 m of the front edge lies outside the corridor. Every step moves the front edge
    # forward: the turn radius v/omega >= 0.2 m / 3 deg = 3.8 m exceeds W/2 = 1.4 m, so every
    # point of the front edge has a positive forward speed. That edge piece sweeps new ground
    # outside the corridor (and outside the start footprint) before any turn can pull it in.
    assert p.metrics.derived_area_m2 > 1e-3
    assert p.metrics.overcut_left_m2 > 1e-3  # the start sticks out on the left


# --- optimal against the baselines ------------------------------------------------------------


@pytest.mark.parametrize("start", OFF_LINE_STARTS + ON_LINE_STARTS, ids=str)
def test_optimal_cuts_no_more_than_any_baseline(start: tuple[float, float, float]) -> None:
    """At an equal step budget: the baselines drive until they converge (up to 4N steps), so
    the optimiser is given as many steps as the baseline took (at least the default N)."""
    req = request(*start)
    for name, baseline in BASELINES.items():
        base = baseline(req)
        steps = min(max(req.limits.max_steps, base.metrics.transition_steps), MAX_STEPS_CAP)
        best = plan(replace(req, limits=replace(req.limits, max_steps=steps)))
        check_plan(best)
        area = base.metrics.derived_area_m2
        assert best.metrics.derived_area_m2 <= area + 1e-6, (name, best.metrics, area)
        if start in OFF_LINE_STARTS:  # overcut is unavoidable: the optimum must beat heuristics
            assert best.metrics.derived_area_m2 < area - 1e-3, (name, best.metrics, area)
        else:
            assert best.metrics.derived_area_m2 <= 1e-6


# --- property tests ----------------------------------------------------------------------------

roadways = st.builds(
    Roadway,
    point_x_m=st.floats(-500.0, 500.0),
    point_y_m=st.floats(-500.0, 500.0),
    heading_rad=st.floats(-math.pi, math.pi),
)
along_m = st.floats(-50.0, 50.0)
lateral_m = st.floats(-1.0, -0.02) | st.floats(0.02, 1.0)  # off the line, within 1 m
heading_deg = st.floats(-8.0, 8.0)
PROPERTY = settings(
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)


@PROPERTY
@given(
    roadway=roadways,
    s=along_m,
    d=lateral_m,
    h=heading_deg,
    slip_left=st.floats(0.1, 0.35),
    slip_right=st.floats(0.1, 0.35),
)
def test_every_plan_meets_every_limit_when_re_simulated(
    roadway: Roadway, s: float, d: float, h: float, slip_left: float, slip_right: float
) -> None:
    req = request_with_slip(request_in_road_frame(s, d, h, roadway), slip_left, slip_right)
    check_plan(plan(req))


@settings(max_examples=15, deadline=None, derandomize=True)
@given(roadway=roadways, s=along_m, d=lateral_m, h=heading_deg)
def test_plan_is_unchanged_by_a_rigid_motion_of_the_scene(
    roadway: Roadway, s: float, d: float, h: float
) -> None:
    """The NLP sees only road-frame data, so the two requests differ by round-off (~1e-13 in
    the start pose): the controls agree to far below IPOPT's 1e-8 tolerance, 1e-6 leaves room
    for a few digits of conditioning; the area to 1e-5 m^2 (shapely round-off at coordinates
    up to 500 m is ~1e-10 m^2, the rest is the controls' 1e-6 times dA/dv of a few m)."""
    here = plan(request_in_road_frame(s, d, h))
    there = plan(request_in_road_frame(s, d, h, roadway))
    assert here.metrics.transition_steps == there.metrics.transition_steps
    np.testing.assert_allclose(there.v, here.v, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(there.omega, here.omega, rtol=0.0, atol=1e-6)
    assert there.metrics.derived_area_m2 == pytest.approx(here.metrics.derived_area_m2, abs=1e-5)
    assert there.metrics.overcut_left_m2 == pytest.approx(here.metrics.overcut_left_m2, abs=1e-5)


# --- requirements ------------------------------------------------------------------------------


INFEASIBLE = {
    "head_may_not_cross": request(requirements=Requirements(head_may_cross_centre_line=False)),
    "constant_controls": request(requirements=Requirements(constant_controls=True)),
    # start at s = 3 m: the bound is relative to the roadway's point, not to the start
    "along_max_too_close": request(y_m=3.0, requirements=Requirements(final_along_max_m=4.0)),
}
"""Requests from the worked example that no plan can meet."""


@functools.cache
def blocking_of(case: str) -> tuple[Relaxation, ...]:
    """What ``plan`` names as blocking the infeasible request ``INFEASIBLE[case]``."""
    with pytest.raises(PlanInfeasible) as info:
        plan(INFEASIBLE[case])
    assert info.value.blocking, "a PlanInfeasible must name what blocks the plan"
    return info.value.blocking


def by_name(blocking: tuple[Relaxation, ...]) -> dict[str, Relaxation]:
    return {b.requirement: b for b in blocking}


@pytest.mark.slow
def test_head_that_may_not_cross_needs_more_steps_or_a_looser_tolerance() -> None:
    names = by_name(blocking_of("head_may_not_cross"))
    steps = names.get("limits.max_steps")
    lateral = names.get("requirements.terminal_lateral_tol_m")
    assert (steps is not None and steps.feasible_from is not None) or lateral is not None, names
    if steps is not None and steps.feasible_from is not None:
        assert isinstance(steps.feasible_from, int | float) and steps.feasible_from > 15
        assert steps.current == 15
    if lateral is not None:
        assert isinstance(lateral.feasible_from, float) and lateral.feasible_from > 0.01


def test_constant_controls_from_the_worked_example_are_infeasible() -> None:
    names = by_name(blocking_of("constant_controls"))
    assert names["requirements.constant_controls"].feasible_from is False


def test_final_along_bound_too_close_to_the_start_is_named() -> None:
    along = by_name(blocking_of("along_max_too_close"))["requirements.final_along_max_m"]
    assert along.current == 4.0
    assert isinstance(along.feasible_from, float) and along.feasible_from > 4.0


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(INFEASIBLE))
def test_each_named_relaxation_makes_the_request_feasible(case: str) -> None:
    """A relaxation with ``alone=True`` makes a plan exist when applied on its own; the
    ``alone=False`` ones (a joint relaxation) do when applied together."""
    req = INFEASIBLE[case]
    failures = []
    blocking = [b for b in blocking_of(case) if b.feasible_from is not None]
    joint = [b for b in blocking if not b.alone]
    trials = [[b] for b in blocking if b.alone] + ([joint] if joint else [])
    for group in trials:
        relaxed_req = req
        for b in group:
            relaxed_req = relaxed(relaxed_req, b)
        try:
            check_plan(plan(relaxed_req))
        except PlanInfeasible as exc:
            names = ", ".join(f"{b.requirement} = {b.feasible_from} {b.unit}" for b in group)
            failures.append(f"{names}: {exc}")
    assert not failures, failures


def test_constant_controls_are_held_when_a_single_arc_lands_on_the_line() -> None:
    # A start from which one arc of 10 steps of (0.6 m, -0.5 deg) lands tangentially on the
    # line: drive that arc backwards from the line (v and omega negated reverse the ODE).
    xs, ys, ths = exact_arc(0.0, 0.0, 0.0, -6.0, math.radians(5.0))
    req = request_in_road_frame(
        float(xs), float(ys), math.degrees(float(ths)),
        requirements=Requirements(constant_controls=True),
    )  # fmt: skip
    p = plan(req)
    check_plan(p)
    assert np.ptp(p.v[: p.metrics.transition_steps]) <= 1e-6


def test_final_along_bounds_are_met_when_feasible() -> None:
    free = plan(request(y_m=3.0))
    s_free = check_plan(free).road_end[0]
    lo, hi = s_free - 1.0, s_free + 0.5  # a window that excludes the unbounded optimum's end
    req = request(y_m=3.0, requirements=Requirements(final_along_min_m=lo, final_along_max_m=hi))
    bounded = check_plan(plan(req))
    assert lo - TERMINAL_TOL <= bounded.road_end[0] <= hi + TERMINAL_TOL


def test_asymmetric_slip_with_a_binding_wheel_limit_on_a_mirrored_start() -> None:
    # Start right of the line (the NLP mirrors it, swapping the tracks). At 0.35 slip a full
    # straight step needs 2 * 0.8/300 / (2 * 0.3 * 0.65) rad/s = 0.131 rpm > 0.125 rpm, so the
    # wheel limit binds and must bind on the right track. No follow-on: that is tested below.
    base = request_with_vehicle(
        request(3.3, 0.0, 86.0, follow_on_steps=0), max_wheel_speed_rpm=0.125
    )
    for slip in ((0.1, 0.35), (0.35, 0.1)):
        p = plan(request_with_slip(base, *slip))
        check_plan(p)
        left, right = wheel_rpm(p.request, p.v, p.omega)
        assert max(np.abs(left).max(), np.abs(right).max()) >= 0.125 * (1 - 1e-4)  # it binds


def test_follow_on_steps_respect_a_binding_wheel_limit() -> None:
    # The same binding limit (0.131 rpm needed for a full straight step, 0.125 rpm allowed):
    # the follow-on steps along the line must be shortened too.
    base = request_with_vehicle(request(3.3, 0.0, 86.0), max_wheel_speed_rpm=0.125)
    check_plan(plan(request_with_slip(base, 0.1, 0.35)))


# --- follow-on and the trivial case -------------------------------------------------------------


@pytest.mark.parametrize(("start", "k"), [((0.8, 0.0, 95.0), 7), ((3.3, 2.0, 86.0), 3)])
def test_follow_on_steps_run_along_the_line(start: tuple[float, float, float], k: int) -> None:
    p = plan(request(*start, follow_on_steps=k))
    resim = check_plan(p)
    follow = p.steps[resim.n_transition :]
    assert len(follow) == k and all(s.section == "follow_on" for s in follow)
    req = p.request
    rq = req.requirements
    # The transition ends within the tolerances; the follow-on's first step removes the residual
    # heading th (|th| <= tol_th) over one arc, moving d by v sinc(th/2) sin(th/2) <= v_max
    # sin(tol_th / 2) (1.4 mm at the defaults); after it the heading is the line's.
    drift = req.limits.max_step_m * math.sin(rq.terminal_heading_tol_rad / 2.0)
    s_prev = resim.road_end[0]
    for q in resim.poses[resim.n_transition + 1 :]:
        s, d = road_coords(req.roadway, q[0], q[1])
        assert abs(d) <= rq.terminal_lateral_tol_m + drift + TERMINAL_TOL
        assert s > s_prev  # moving forward along the line
        s_prev = float(s)
    for q in resim.poses[resim.n_transition + 1 :]:
        assert abs(heading_error(req.roadway, float(q[2]))) <= 1e-9


def test_no_follow_on_steps_when_none_are_asked_for() -> None:
    p = plan(request(follow_on_steps=0))
    check_plan(p)
    assert all(s.section == "transition" for s in p.steps)


@PROPERTY
@given(roadway=roadways, s=along_m, k=st.integers(0, 8))
def test_already_on_the_line_needs_no_transition(roadway: Roadway, s: float, k: int) -> None:
    p = plan(request_in_road_frame(s, 0.0, 0.0, roadway, follow_on_steps=k))
    check_plan(p)
    assert p.metrics.transition_steps == 0
    assert len(p.steps) == k
    assert p.metrics.derived_area_m2 <= 1e-9  # driving along the line, corners at |d| = 1.4 m


def test_exactly_on_the_default_line() -> None:
    p = plan(request(2.0, 0.0, 90.0))
    assert check_plan(p).n_transition == 0


def test_limits_tighter_than_the_defaults_still_hold() -> None:
    lim = Limits(max_step_m=0.6, max_turn_rad_per_step=math.radians(2.0), max_steps=20)
    check_plan(plan(request(0.8, 0.0, 93.0, limits=lim)))
