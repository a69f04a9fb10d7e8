"""Closed loops round a bend: the same seeds on the straight roadway and on ``BEND_ROADWAY``.

The tracker's errors, replan thresholds and convergence band are taken against the plan's
reference, which on a bend follows the curved line; the residuals are offsets from the curved
centre line (``Roadway.pose_to_road``). docs/tracking.md, "Round a bend", has the measurement.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest

from planner.model.errors import InvalidParameter
from planner.model.problem import Pose
from planner.sim.scenarios import (
    BEND_ANGLE_DEG,
    BEND_RADIUS_M,
    BEND_ROADWAY,
    BEND_TANGENT_POINT_M,
    scenario,
)
from planner.sim.simulation import SimulationConfig, SimulationResult, run_seeds, simulate
from tests.oracle import check_plan, road_coords

SEEDS = range(40)
ARC_END_M = BEND_TANGENT_POINT_M + BEND_RADIUS_M * math.radians(BEND_ANGLE_DEG)


@pytest.fixture(scope="module")
def straight_runs() -> list[SimulationResult]:
    return run_seeds(scenario("traj1-noisy-svdukf"), SEEDS)


@pytest.fixture(scope="module")
def bend_runs() -> list[SimulationResult]:
    return run_seeds(scenario("bend-noisy-svdukf"), SEEDS)


def test_the_bend_scenarios_are_the_straight_ones_on_the_bend() -> None:
    pairs = (("traj1-clean", "bend-clean"), ("traj1-noisy-svdukf", "bend-noisy-svdukf"))
    for straight, bend in pairs:
        a, b = scenario(straight), scenario(bend)
        assert b.request == replace(a.request, roadway=BEND_ROADWAY)
        others = [f.name for f in fields(SimulationConfig) if f.name != "request"]
        assert [getattr(a, n) for n in others] == [getattr(b, n) for n in others]
    # the worked example's start lies on the first tangent, 8 m before the bend
    s, d = road_coords(BEND_ROADWAY, np.array([0.8]), np.array([0.0]))
    assert (float(s[0]), float(d[0])) == pytest.approx((0.0, 1.2), abs=1e-12)


def test_the_clean_run_round_the_bend_converges_as_on_the_straight() -> None:
    straight, bend = simulate(scenario("traj1-clean")), simulate(scenario("bend-clean"))
    assert straight.metrics.converged_step == 14
    assert bend.metrics.converged_step == 15
    end = bend.steps[-1]
    assert abs(end.true_error[1]) < 1e-4 and abs(end.true_error[2]) < 1e-5
    assert bend.metrics.residual_lateral_m < 0.0101  # the plan's own end offset (0.0087 m)
    s_tail, _ = road_coords(BEND_ROADWAY, *np.array([r.true_pose[:2] for r in bend.steps[-5:]]).T)
    assert np.all((s_tail > BEND_TANGENT_POINT_M + 5.0) & (s_tail < ARC_END_M))  # on the arc


def test_the_residual_round_the_bend_is_within_1_2x_of_the_straight(
    straight_runs: list[SimulationResult], bend_runs: list[SimulationResult]
) -> None:
    """The issue's criterion, on seeds 0-39 (docs/tracking.md has the measured ratios).

    The bend costs turn authority: on the arc the reference already turns 1.4 deg per step, so
    a correction toward the inside of the bend has 1.6 deg of the 3 deg limit left, against
    the slip's 2.7 deg kick (1 sigma); fewer runs may settle into the 0.15 m / 4 deg band by
    step 30, but at least three quarters as many as on the straight.
    """
    lat_straight = np.array([r.metrics.residual_lateral_m for r in straight_runs])
    lat_bend = np.array([r.metrics.residual_lateral_m for r in bend_runs])
    ratio = float(lat_bend.mean() / lat_straight.mean())
    assert ratio <= 1.2, ratio
    conv_straight = sum(r.metrics.converged_step is not None for r in straight_runs)
    conv_bend = sum(r.metrics.converged_step is not None for r in bend_runs)
    assert conv_bend >= 0.75 * conv_straight, (conv_straight, conv_bend)
    for r in bend_runs:
        assert r.steps[-1].output.status == "executing"
        assert all(s.output.measurement.accepted for s in r.steps)
        s_tail, _ = road_coords(BEND_ROADWAY, *np.array([x.true_pose[:2] for x in r.steps[-5:]]).T)
        assert np.all((s_tail > BEND_TANGENT_POINT_M) & (s_tail < ARC_END_M))  # measured on the arc


def test_every_plan_of_the_runs_round_the_bend_follows_the_curved_line(
    bend_runs: list[SimulationResult],
) -> None:
    """The initial plans and every replan (some of the 40 runs replan) keep the roadway and
    pass the oracle, follow-on steps included: the reference the tracker measures its errors
    against turns with the line."""
    replans = 0
    for r in bend_runs:
        new = [s.output.plan for s in r.steps if s.output.plan is not None]
        replans += len(new)
        for p in [r.plan, *new]:
            assert p.request.roadway == BEND_ROADWAY
            check_plan(p)
    assert replans >= 1  # the replans are covered too


def test_a_start_offset_on_the_arc_is_named_against_the_tangent() -> None:
    # on the arc at s = 30 m the tangent heads 48 deg from +X, 42 deg off the first tangent;
    # the start heads along it, so the lateral offset moves the machine out of the corridor,
    # not the along one (against the first tangent the along one would count for more)
    x, y, th = BEND_ROADWAY.pose_to_mine([30.0, 0.0, 0.0])
    req = replace(scenario("bend-clean").request, start=Pose(float(x), float(y), float(th)))
    with pytest.raises(InvalidParameter, match=r"start_offset\.lateral_m"):
        SimulationConfig(req, start_offset=(3.0, 4.0, 0.0))
