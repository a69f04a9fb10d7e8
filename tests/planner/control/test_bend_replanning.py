"""The tracker on a roadway with bends: uncertainty across the curved line, replans that keep
the request's roadway and keep-out zones, and a closed loop that replans on the arc."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.control.belief import lateral_sigma
from planner.control.config import TrackerConfig
from planner.control.tracking import start, step
from planner.estimation.ukf import UKFState
from planner.model.keep_out import KeepOutZone
from planner.model.roadway import Roadway
from planner.sim.plant import CLEAN, Plant
from planner.sim.scenarios import BEND_ROADWAY, scenario
from planner.sim.simulation import tracker_config
from tests.common import VEHICLE, offset
from tests.oracle import check_plan, oracle_line, road_coords

FAR_ZONE = KeepOutZone("old working", ((100.0, 0.0), (104.0, 0.0), (104.0, 4.0), (100.0, 4.0)))
"""A keep-out zone far from every plan here: it must reach every replan's request."""


def belief_at(pose: np.ndarray, sigma_x: float, sigma_y: float) -> UKFState:
    P = np.diag([sigma_x**2, sigma_y**2, 1e-4, 1e-4, 1e-4])
    return UKFState(np.array([*pose, 0.225, 0.225]), P, 0, 0)


@pytest.mark.parametrize("s_m", [3.0, 20.0, 50.0, 60.0])
def test_the_lateral_sigma_is_across_the_tangent_at_the_estimate(s_m: float) -> None:
    config = tracker_config(scenario("bend-noisy-svdukf"))
    pose = BEND_ROADWAY.pose_to_mine([s_m, 0.4, 0.0])
    got = lateral_sigma(config, belief_at(pose, 0.05, 0.02))
    h = oracle_line(BEND_ROADWAY).tangent(s_m)  # the oracle's tangent, not the roadway's
    # the normal (-sin h, cos h) against diag(0.05^2, 0.02^2)
    assert got == pytest.approx(math.hypot(0.05 * math.sin(h), 0.02 * math.cos(h)), rel=1e-12)


def test_the_lateral_sigma_on_a_straight_roadway_is_unchanged() -> None:
    config = tracker_config(scenario("traj1-noisy-svdukf"))
    belief = belief_at(np.array([0.8, 3.0, 1.6]), 0.05, 0.02)
    n = Roadway().normal
    assert lateral_sigma(config, belief) == math.sqrt(float(n @ belief.P[:2, :2] @ n))


def test_a_replan_request_keeps_the_roadway_and_the_keep_out_zones() -> None:
    base = scenario("bend-clean").request
    config = TrackerConfig(request=replace(base, keep_out=(FAR_ZONE,)))
    req = config.planning_request([3.0, 12.0, 1.2], follow_on_steps=17)
    assert req.roadway is BEND_ROADWAY
    assert req.keep_out == (FAR_ZONE,)
    assert (req.start.x_m, req.start.y_m, req.follow_on_steps) == (3.0, 12.0, 17)
    full = replace(config, step_margin=1.0, turn_margin=1.0).planning_request([3.0, 12.0, 1.2], 17)
    assert full.roadway is BEND_ROADWAY and full.keep_out == (FAR_ZONE,)


def test_a_closed_loop_round_the_bend_replans_on_the_arc_and_converges() -> None:
    """A noise-free run of ``bend-clean``: at step 16, on the arc, the machine is pushed 0.7 m
    to the outside of the bend (past the 0.5 m lateral threshold); the tracker replans from
    there with the request's roadway and zones and brings the machine back onto the curved line.
    """
    cfg = scenario("bend-clean", steps=45)
    config = replace(tracker_config(cfg), request=replace(cfg.request, keep_out=(FAR_ZONE,)))
    state, first = start(config)
    plant = Plant(first.request.start.as_tuple(), VEHICLE, CLEAN, seed=0)
    plans, s_at_replan = [], []
    for k in range(cfg.steps):
        if k == 15:
            plant.pose = offset(plant.pose, lateral=0.7)  # left of a right bend: outside
        state, out = step(config, state, plant.measure())
        assert out.measurement.accepted and out.status in ("executing", "succeeded")
        if out.plan is not None:
            plans.append(out.plan)
            s_at_replan.append(float(road_coords(BEND_ROADWAY, *plant.pose[:2])[0]))
        plant.step(out.command.wheel_left_rad_per_step, out.command.wheel_right_rad_per_step)
    assert len(plans) == 1 and state.replans == 1
    assert 8.0 < s_at_replan[0] < 55.0  # on the arc
    (new,) = plans
    assert new.request.roadway is BEND_ROADWAY and new.request.keep_out == (FAR_ZONE,)
    check_plan(new)  # the replan, follow-on included, turns with the curved line
    s, d = road_coords(BEND_ROADWAY, np.array([plant.pose[0]]), np.array([plant.pose[1]]))
    assert 8.0 < float(s[0]) < 55.0  # still on the arc at the end
    assert abs(float(d[0])) < 0.011  # back on the centre line (the plan's own 0.01 m)
    assert np.abs(out.error[1:]).max() < 1e-3  # and on its reference
