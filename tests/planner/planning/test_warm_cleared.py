"""The warm replan's second correction (``warm.cleared``): the corrected controls moved until
every body corner is back in the corridor, or in the start footprint where that sticks out.

Checked against independent references: the corners' tracks against ``vehicle.subposes`` and
``vehicle.body_points`` (numpy, not CasADi) and their Jacobian against central differences of
those; the cleared controls' corners, end pose and limits re-simulated by the oracle's arc
step and checked limit by limit; "cuts nothing" by the exact shapely score; the replan against
the cold plan of the same request.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.model.vehicle import (
    CORNERS,
    body_points,
    inverse_kinematics,
    max_wheel_speed_rad_per_step,
    subposes,
)
from planner.planning.assemble import corners_cut, plan_controls
from planner.planning.geometry import DEFAULT_SAMPLES_PER_STEP, score
from planner.planning.search import CORRECTED_STATUS, WARM_GUESS, WarmStart, plan
from planner.planning.warm import TARGET_SHARE, cleared, corner_tracks, corrected
from tests.common import request_in_road_frame
from tests.oracle import check_plan, resimulate
from tests.planner.planning.test_warm import count_solves, guess
from tests.planner.planning.test_warm_replans import off_path

CUTTING = (-0.14, 0.78, 10.4)
"""(s [m], d [m], heading [deg]) in the road frame: the plan from it swings its rear left
corner out of the corridor (it cuts 0.29 m^2), and the replans 1 cm / 0.1 deg off its path
have plans that cut nothing, which the corrected controls alone miss."""
AREA_EQUAL_M2 = 1e-6


@functools.cache
def cutting() -> Plan:
    p = plan(request_in_road_frame(*CUTTING))
    assert p.metrics.derived_area_m2 > 0.1
    return p


def start_frame_corners(req: PlanRequest, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Body corners at sub-poses 1.. of the transition in the start's body frame, (K, 4, 2),
    by numpy (vehicle.subposes and body_points)."""
    sub = subposes(req.start.as_tuple(), v, w, DEFAULT_SAMPLES_PER_STEP)[1:]
    pts = body_points(sub, req.vehicle)
    corners = np.stack([pts[c] for c in CORNERS], axis=1)
    x0, y0, th0 = req.start.as_tuple()
    rel = corners - np.array([x0, y0])
    c, s = math.cos(th0), math.sin(th0)
    return np.stack([rel[..., 0] * c + rel[..., 1] * s, rel[..., 1] * c - rel[..., 0] * s], -1)


@settings(max_examples=30, deadline=None)
@given(
    heading_deg=st.floats(-10.0, 10.0),
    steps=st.lists(st.floats(0.2, 0.8), min_size=1, max_size=6),
    turns_deg=st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6),
)
def test_the_corner_tracks_are_the_body_points_and_their_jacobian_is_right(
    heading_deg: float, steps: list[float], turns_deg: list[float]
) -> None:
    """The compiled tracks equal numpy's body points at every sub-pose (1e-9 m), and their
    Jacobian equals central differences of numpy's (1e-6)."""
    req = request_in_road_frame(0.0, 0.4, heading_deg)
    n = len(steps)
    v, w = np.array(steps), np.radians(np.array(turns_deg[:n]))
    veh = req.vehicle
    body = (veh.reference_from_front_m, veh.rear_from_reference_m, veh.width_m / 2.0)
    xs, ys, jx, jy = corner_tracks(n, np.concatenate([v, w]), *body)
    ref = start_frame_corners(req, v, w)  # (K, 4, 2)
    np.testing.assert_allclose(xs, ref[..., 0].ravel(), rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(ys, ref[..., 1].ravel(), rtol=0.0, atol=1e-9)
    h = 1e-6
    for i in range(2 * n):
        dx = np.zeros(2 * n)
        dx[i] = h
        up = start_frame_corners(req, v + dx[:n], w + dx[n:])
        down = start_frame_corners(req, v - dx[:n], w - dx[n:])
        fd = (up - down) / (2 * h)
        np.testing.assert_allclose(jx[:, i], fd[..., 0].ravel(), rtol=0.0, atol=1e-6)
        np.testing.assert_allclose(jy[:, i], fd[..., 1].ravel(), rtol=0.0, atol=1e-6)


def assert_clear(req: PlanRequest, v: np.ndarray, w: np.ndarray) -> None:
    """Every corner at every sub-pose of the transition in the corridor or in the start
    footprint, the end within the tolerances it aims at, and the step, turn, turn-change and
    wheel-speed limits kept: re-simulated by numpy and the oracle, not by ``cleared``."""
    veh, lim, tol = req.vehicle, req.limits, req.requirements
    corners = start_frame_corners(req, v, w)
    x0, y0, th0 = req.start.as_tuple()
    c, s = math.cos(th0), math.sin(th0)
    world = np.stack(
        [
            x0 + corners[..., 0] * c - corners[..., 1] * s,
            y0 + corners[..., 0] * s + corners[..., 1] * c,
        ],
        -1,
    )
    lateral = req.roadway.to_road(world.reshape(-1, 2))[:, 1]
    in_corridor = np.abs(lateral) <= req.roadway.half_width_m
    in_start = (
        (corners[..., 0].ravel() >= -veh.rear_from_reference_m - 1e-9)
        & (corners[..., 0].ravel() <= veh.reference_from_front_m + 1e-9)
        & (np.abs(corners[..., 1].ravel()) <= veh.width_m / 2.0 + 1e-9)
    )
    assert np.all(in_corridor | in_start)
    end = resimulate(req.start.as_tuple(), v, w)[-1]
    assert abs(end[0] - 2.0) <= TARGET_SHARE * tol.terminal_lateral_tol_m + 1e-9  # line x = 2
    assert abs(end[2] - math.pi / 2) <= tol.terminal_heading_tol_rad + 1e-9
    assert v.min() >= lim.min_step_m - 1e-9 and v.max() <= lim.max_step_m + 1e-9
    assert np.abs(w).max() <= lim.max_turn_rad_per_step + 1e-9
    assert np.abs(np.diff(w)).max() <= lim.max_turn_change_rad_per_step + 1e-9
    wl, wr = inverse_kinematics(v, w, veh, req.slip)
    w_max = max_wheel_speed_rad_per_step(veh, lim.step_duration_s)
    assert max(np.abs(wl).max(), np.abs(wr).max()) <= w_max * (1 + 1e-9)


@pytest.mark.parametrize("k", [3, 6, 9])
def test_the_cleared_controls_keep_every_corner_in_and_every_limit(k: int) -> None:
    """Where the corrected controls swing a corner out of the corridor, the cleared ones keep
    each corner in the corridor or in the start footprint, end within the tolerances and keep
    the step, turn, turn-change and wheel-speed limits, all re-simulated independently."""
    p = cutting()
    req = off_path(p, k, 0.01 if k % 2 else -0.01, 0.1 if k % 2 else -0.1)
    fixed = corrected(req, *guess(p, k))
    assert fixed is not None
    assert corners_cut(req, *fixed) is not False  # the case tests something
    out = cleared(req, *fixed)
    assert out is not None
    assert_clear(req, *out)


@settings(max_examples=40, deadline=None)
@given(
    d=st.floats(-1.3, 1.3),
    heading_deg=st.floats(-8.0, 8.0),
    turns_deg=st.lists(st.floats(-3.0, 3.0), min_size=15, max_size=15),
)
def test_whatever_cleared_returns_keeps_every_corner_in_and_every_limit(
    d: float, heading_deg: float, turns_deg: list[float]
) -> None:
    """From any start within 1.3 m and 8 deg of the line and any guess of full steps and turns
    within the turn limit (which may break the turn-change limit and miss the line by metres),
    ``cleared`` returns None or controls that pass ``assert_clear``."""
    req = request_in_road_frame(0.0, d, heading_deg)
    out = cleared(req, np.full(15, 0.8), np.radians(np.array(turns_deg)))
    if out is not None:
        assert_clear(req, *out)


@pytest.mark.parametrize("k", [3, 6, 9])
def test_a_replan_along_a_cutting_plan_takes_no_solve(
    monkeypatch: pytest.MonkeyPatch, k: int
) -> None:
    """The corrected controls cut (the exact score says so); the cleared ones are the plan:
    no IPOPT solve, the oracle accepts it, it cuts nothing, and the cold plan of the same
    request is no better."""
    p = cutting()
    req = off_path(p, k, 0.01 if k % 2 else -0.01, 0.1 if k % 2 else -0.1)
    fixed = corrected(req, *guess(p, k))
    assert fixed is not None
    _, before = score(req.start.as_tuple(), *plan_controls(req, *fixed), req.vehicle, req.roadway)
    assert before.derived_area_m2 > 1e-4  # the first correction alone cuts
    cold = plan(req)
    solves = count_solves(monkeypatch)
    warm = plan(req, warm=WarmStart.from_plan(p, k))
    assert solves == []
    [only] = warm.solver.candidates
    assert (only.guess, only.status, only.iterations) == (WARM_GUESS, CORRECTED_STATUS, 0)
    check_plan(warm)
    _, areas = score(req.start.as_tuple(), warm.v, warm.omega, req.vehicle, req.roadway)
    assert areas.derived_area_m2 == 0.0
    assert warm.metrics.derived_area_m2 <= cold.metrics.derived_area_m2 + AREA_EQUAL_M2
    assert warm.metrics.transition_steps == cold.metrics.transition_steps


def test_nothing_clears_a_front_that_starts_out_of_the_corridor() -> None:
    """1.4 m left of the line, heading 6 deg further left: a front corner starts over 0.5 m
    outside the corridor, and a third of a step (at most 0.27 m on, 1 deg turned) cannot
    bring it back: the cut cannot be avoided and ``cleared`` gives up."""
    req = request_in_road_frame(0.0, 1.4, 6.0)
    pts = body_points(np.array(req.start.as_tuple()), req.vehicle)
    fronts = np.stack([pts["front_left"], pts["front_right"]])
    out = np.abs(req.roadway.to_road(fronts)[:, 1]) - req.roadway.half_width_m
    assert out.max() > 0.5
    assert cleared(req, np.full(15, 0.8), np.zeros(15)) is None


def test_no_clearing_on_a_bend() -> None:
    from tests.planner.planning.test_bend_planning import RIGHT

    req = request_in_road_frame(10.0, 0.3, 1.0, roadway=RIGHT)
    assert cleared(req, np.full(15, 0.8), np.zeros(15)) is None
