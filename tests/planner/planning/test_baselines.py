"""The baseline planners against the independent re-simulation oracle of test_planning.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.planning.baselines import BASELINES, STEP_CAP_FACTOR
from tests.common import (
    OFF_LINE_STARTS,
    ON_LINE_STARTS,
    request,
    request_in_road_frame,
    request_with_slip,
    request_with_vehicle,
)
from tests.oracle import (
    check_plan,
    head_clearance,
    resimulate,
    road_coords,
    wheel_rpm,
)

STARTS = OFF_LINE_STARTS + ON_LINE_STARTS


def check_baseline(p: Plan, name: str) -> None:
    """Every limit, convergence within the baseline's cap, and the metrics (via the oracle)."""
    req = p.request
    assert p.planner == name
    assert p.solver.status == "heuristic"
    resim = check_plan(p, step_cap=STEP_CAP_FACTOR * req.limits.max_steps, requirements=False)
    n = resim.n_transition
    assert p.metrics.transition_steps == n
    # the baseline stops at the first step that meets the terminal tolerances, not later
    rq = req.requirements
    for q in resim.poses[:n]:
        _, d = road_coords(req.roadway, q[0], q[1])
        th = math.remainder(float(q[2]) - req.roadway.heading_rad, 2.0 * math.pi)
        assert abs(d) > rq.terminal_lateral_tol_m or abs(th) > rq.terminal_heading_tol_rad
    # the head-crossing flag is reported, not enforced: it must match the dense re-simulation
    clearance = head_clearance(req, p.v[:n], p.omega[:n])
    if abs(clearance) > 1e-3:
        assert p.metrics.head_crossed_centre_line == (clearance < 0.0)


@pytest.mark.parametrize("name", sorted(BASELINES))
@pytest.mark.parametrize("start", STARTS, ids=str)
def test_baseline_meets_the_limits_and_converges(
    name: str, start: tuple[float, float, float]
) -> None:
    check_baseline(BASELINES[name](request(*start)), name)


@pytest.mark.parametrize("name", sorted(BASELINES))
@pytest.mark.parametrize(
    "road_start",
    [(-20.0, 0.8, -6.0), (35.0, -0.9, 7.0), (0.0, 0.4, 8.0)],
    ids=str,
)
def test_baseline_on_a_rotated_roadway(name: str, road_start: tuple[float, float, float]) -> None:
    from planner.model.roadway import Roadway

    roadway = Roadway(point_x_m=-120.0, point_y_m=40.0, heading_rad=math.radians(-137.0))
    check_baseline(BASELINES[name](request_in_road_frame(*road_start, roadway)), name)


def binding_wheel_limit(start: tuple[float, float, float]) -> PlanRequest:
    """A full 0.8 m step turning 3 deg needs (2*0.8 + 0.0524*2.2)/300 / (2*0.3*0.775) rad/s =
    0.117 rpm at the default slip, a straight one 0.110 rpm: a 0.115 rpm limit binds in turns
    but not on the straight follow-on."""
    return request_with_vehicle(request(*start), max_wheel_speed_rpm=0.115)


@pytest.mark.parametrize("name", sorted(BASELINES))
@pytest.mark.parametrize("start", OFF_LINE_STARTS[:3], ids=str)
def test_baseline_with_a_binding_wheel_limit(name: str, start: tuple[float, float, float]) -> None:
    p = BASELINES[name](binding_wheel_limit(start))
    check_baseline(p, name)
    left, right = wheel_rpm(p.request, p.v, p.omega)
    assert max(np.abs(left).max(), np.abs(right).max()) >= 0.115 * (1 - 1e-9)  # it binds


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_baseline_with_asymmetric_slip(name: str) -> None:
    for slip in ((0.1, 0.35), (0.35, 0.1)):
        check_baseline(BASELINES[name](request_with_slip(request(3.3, 0.0, 86.0), *slip)), name)


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_baseline_already_on_the_line_takes_no_step(name: str) -> None:
    p = BASELINES[name](request(2.0, 4.0, 90.0))
    check_baseline(p, name)
    assert p.metrics.transition_steps == 0
    assert p.metrics.final_lateral_error_m == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_baseline_final_errors_match_the_re_simulation(name: str) -> None:
    req = request()
    p = BASELINES[name](req)
    n = p.metrics.transition_steps
    end = resimulate(req.start.as_tuple(), p.v[:n], p.omega[:n])[-1]
    _, d = road_coords(req.roadway, end[0], end[1])
    assert p.metrics.final_lateral_error_m == pytest.approx(abs(float(d)), abs=1e-9)
    th = math.remainder(float(end[2]) - req.roadway.heading_rad, 2.0 * math.pi)
    assert p.metrics.final_heading_error_rad == pytest.approx(abs(th), abs=1e-9)
